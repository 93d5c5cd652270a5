// marla-learner: the learner process of the distributed runtime. Thin main over RunLearner.
#include <spdlog/sinks/basic_file_sink.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <atomic>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <utility>
#include <zmq.hpp>

#include "env/config.h"
#include "learner/data_parallel.h"
#include "learner/learner_rank.h"
#include "learner/learner_server.h"
#include "learner/run_directory.h"
#include "process/checkpoint_file.h"
#include "process/command_line.h"
#include "process/stop_signal.h"
#include "wire/curve.h"

int main(int argc, char** argv) {
  CLI::App app{
      "marla-learner: the MARLA learner. Workers (marla-worker --learner ENDPOINT) join at any time, get the "
      "config and the current weights, and stream episodes; the learner trains with PPO and sends new weights "
      "back. Writes the run directory (config, metrics.csv, checkpoints, ingest.json with the message counters). "
      "SIGINT/SIGTERM: final checkpoint, workers told to stop, exit 0."};
  std::string config_path, resume_dir, run_dir, bind = "tcp://127.0.0.1:5555";
  std::optional<uint64_t> steps;
  auto* config_opt = app.add_option("--config", config_path, "Experiment config (env, ppo, runtime sections)")
                         ->check(CLI::ExistingFile);
  auto* resume_opt =
      app.add_option("--resume", resume_dir, "Continue the run in this directory from its latest checkpoint")
          ->check(CLI::ExistingDirectory);
  config_opt->excludes(resume_opt);
  app.add_option("--bind", bind,
                 "Endpoint to listen on; port 0 picks a free one. Loopback by default: tcp://*:PORT listens on "
                 "every interface, without authentication (anyone who reaches the port can read the weights and "
                 "send trajectories)")
      ->capture_default_str();
  app.add_option("--run-dir", run_dir, "Run directory (default runs/<config name>-<time>)");
  app.add_option("--steps", steps, "Agent-steps to train in total (default: ppo.total_agent_steps)")
      ->check(CLI::Range(uint64_t{1}, uint64_t{1} << 50));
  std::string secret_path, allow_dir;
  bool insecure_bind_all = false;
  auto* secret_opt = app.add_option("--curve-secret", secret_path,
                                    "The learner's CURVE secret key file (marla keygen): encrypt and authenticate")
                         ->check(CLI::ExistingFile);
  auto* allow_opt = app.add_option("--allow", allow_dir, "Directory of the *.public keys of the workers to admit")
                        ->check(CLI::ExistingDirectory);
  secret_opt->needs(allow_opt);
  allow_opt->needs(secret_opt);
  app.add_flag("--insecure-bind-all", insecure_bind_all,
               "Allow a non-loopback --bind without CURVE (anyone who reaches the port can read the weights and "
               "inject trajectories)");
  bool ingest_only = false;
  app.add_flag("--ingest-only", ingest_only,
               "Capacity test: accept, check and decode trajectories, never train (stop with Ctrl-C)");
  int rank = 0, ranks = 1;
  std::string rendezvous;
  int rank_timeout_s = 60;
  app.add_option("--ranks", ranks,
                 "Data-parallel learner ranks of the run: rank 0 is the learner (workers, run directory, "
                 "checkpoints); ranks 1 .. R-1 (--rank) take a shard of every minibatch and hold no files")
      ->check(CLI::Range(1, 256))
      ->capture_default_str();
  app.add_option("--rank", rank, "This process's rank (0 .. --ranks - 1); under srun: $SLURM_PROCID")
      ->check(CLI::Range(0, 255))
      ->capture_default_str();
  app.add_option("--rendezvous", rendezvous,
                 "Where the ranks meet (with --ranks > 1): file:PATH (one host or a shared filesystem; PATH must "
                 "not exist yet) or tcp:HOST:PORT (rank 0 serves it)");
  std::string rank_interface;
  app.add_option("--rank-interface", rank_interface,
                 "Network interface the ranks' gradients travel on (e.g. eth1; under Slurm $MARLA_RANK_INTERFACE); "
                 "default: the address this host's name resolves to, which on a multi-homed host may be another "
                 "network than the one the ranks share");
  app.add_option("--rank-timeout-s", rank_timeout_s,
                 "A rank that does not answer for this long has gone: the run stops (resume with any --ranks)")
      ->check(CLI::Range(5, 3600))
      ->capture_default_str();
  if (const std::optional<int> status = marla::ParseCommandLine(app, argc, argv)) return *status;
  if (ranks > 1 && rendezvous.empty()) {
    std::cerr << "marla-learner: --ranks " << ranks << " needs --rendezvous file:PATH or tcp:HOST:PORT\n";
    return 2;
  }
  if (rank >= ranks) {
    std::cerr << "marla-learner: --rank " << rank << " is not below --ranks " << ranks << "\n";
    return 2;
  }
  std::unique_ptr<marla::DataParallelGroup> group;
  if (ranks > 1) {
    try {
      group =
          marla::DataParallelGroup::Join(rendezvous, rank, ranks, std::chrono::seconds(rank_timeout_s), rank_interface);
      if (rank > 0) {
        const uint64_t updates = marla::ServeAsLearnerRank(*group);
        spdlog::info("learner rank {} of {}: {} updates; rank 0 ended the run", rank, ranks, updates);
        return 0;
      }
    } catch (const std::exception& e) {
      std::cerr << "marla-learner: " << e.what() << "\n";
      return 1;
    }
  }

  marla::ExperimentConfig config;
  marla::LearnerOptions options;
  try {
    marla::RunConfig run = marla::LoadRunConfig(config_path, resume_dir, run_dir);
    config = std::move(run.config);
    options.run_dir = run.run_dir;
    options.resume = run.resume;
  } catch (const std::exception& e) {
    std::cerr << "marla-learner: " << e.what() << "\n";
    return 2;
  }
  // The log goes to stderr and to <run_dir>/logs/learner.log (appended across restarts).
  try {
    std::filesystem::create_directories(std::filesystem::path(options.run_dir) / "logs");
    auto file = std::make_shared<spdlog::sinks::basic_file_sink_mt>(
        (std::filesystem::path(options.run_dir) / "logs" / "learner.log").string());
    spdlog::default_logger()->sinks().push_back(file);
  } catch (const std::exception& e) {
    std::cerr << "marla-learner: cannot write the log into " << options.run_dir << ": " << e.what() << "\n";
    return 2;
  }
  spdlog::flush_every(std::chrono::seconds(1));
  try {
    if (!secret_path.empty()) {
      options.curve_secret = marla::ReadSecretKey(secret_path);
      options.allowed_keys = marla::ReadAllowList(allow_dir);
      spdlog::info("CURVE on: {} worker keys allowed from {}", options.allowed_keys.size(), allow_dir);
    }
  } catch (const std::exception& e) {
    std::cerr << "marla-learner: " << e.what() << "\n";
    return 2;
  }
  options.insecure_bind_all = insecure_bind_all;
  options.bind = bind;
  options.ingest_only = ingest_only;
  options.total_steps = steps;
  options.ranks = group.get();
  options.stop = &marla::InstallStopOnSignals();
  marla::ProgressLine progress(stderr, isatty(STDERR_FILENO));
  options.on_update = [&](const marla::TrainProgress& p) { progress.Update(p); };
  options.on_bound = [&](const std::string& endpoint) {
    // For scripts and `marla train`: the resolved endpoint, written atomically.
    marla::WriteFileAtomically((std::filesystem::path(options.run_dir) / "endpoint").string(), endpoint + "\n");
  };
  try {
    const marla::LearnerReport report = marla::RunLearner(config, options);
    progress.Finish();
    spdlog::info("{} agent-steps, {} updates in {}{}; final checkpoint {}", report.agent_steps, report.updates,
                 marla::FormatDuration(report.wall_seconds), report.stopped_early ? " (stopped)" : "",
                 report.final_checkpoint);
  } catch (const marla::ListenError& e) {
    progress.Finish();
    std::cerr << "marla-learner: " << e.what() << "\n";
    return 2;
  } catch (const zmq::error_t& e) {
    progress.Finish();
    std::cerr << "marla-learner: ZeroMQ failed while running: " << e.what() << "\n";
    return 1;
  } catch (const marla::ConfigError& e) {
    progress.Finish();
    std::cerr << "marla-learner: " << e.what() << "\n";
    return 2;
  } catch (const marla::DataParallelError& e) {
    progress.Finish();
    std::cerr << "marla-learner: " << e.what()
              << "; the run stopped at its last checkpoint (its last update, unless the log says the final checkpoint "
                 "failed): continue it with --resume "
              << options.run_dir << " (any --ranks)\n";
    return 1;
  } catch (const std::exception& e) {
    progress.Finish();
    std::cerr << "marla-learner: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
