// marla-worker: a rollout worker of the distributed runtime. Thin main over RunWorker.
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <atomic>
#include <iostream>
#include <optional>
#include <zmq.hpp>

#include "process/command_line.h"
#include "process/stop_signal.h"
#include "rollout_worker/worker_client.h"
#include "wire/curve.h"

int main(int argc, char** argv) {
  CLI::App app{
      "marla-worker: a MARLA rollout worker. Joins a learner (marla-learner), receives the experiment config, "
      "its episode stream and the current weights, and streams complete episodes back. Needs nothing else; "
      "survives learner restarts (rejoins by itself). Exits 0 when the learner ends the run or on "
      "SIGINT/SIGTERM, 2 when the learner refuses it for good."};
  marla::WorkerOptions options;
  app.add_option("--learner", options.learner, "The learner's endpoint, e.g. tcp://HOST:5555")->required();
  app.add_option("--envs", options.num_envs, "Environments stepped together (default: the config's ppo.rollout_envs)")
      ->check(CLI::Range(1, 65536));
  app.add_option("--id", options.name, "A name for this worker in the learner's logs (default: host:pid)");
  app.add_option("--learner-timeout-ms", options.learner_timeout_ms,
                 "Without a message from the learner this long, rebuild the socket and join again (a learner busy "
                 "validating sends KeepAlive 4 times a second)")
      ->capture_default_str()
      ->check(CLI::Range(500, 3600000));
  std::string secret_path, server_public_path;
  auto* secret_opt = app.add_option("--curve-secret", secret_path, "This worker's CURVE secret key file (marla keygen)")
                         ->check(CLI::ExistingFile);
  auto* server_opt = app.add_option("--server-public", server_public_path, "The learner's CURVE public key file")
                         ->check(CLI::ExistingFile);
  secret_opt->needs(server_opt);
  server_opt->needs(secret_opt);
  if (const std::optional<int> status = marla::ParseCommandLine(app, argc, argv)) return *status;
  try {
    if (!secret_path.empty()) {
      options.curve_secret = marla::ReadSecretKey(secret_path);
      options.server_public = marla::ReadPublicKey(server_public_path);
    }
  } catch (const std::exception& e) {
    std::cerr << "marla-worker: " << e.what() << "\n";
    return 2;
  }
  if (options.name.empty()) {
    char host[256] = {0};
    gethostname(host, sizeof host - 1);
    options.name = std::string(host) + ":" + std::to_string(getpid());
  }
  options.stop = &marla::InstallStopOnSignals();
  try {
    const marla::WorkerReport report = marla::RunWorker(options);
    spdlog::info("worker {}: {} batches, {} agent-steps sent ({} send failures, {} joins): {}", options.name,
                 report.batches_sent, report.steps_sent, report.send_failures, report.joins, report.reason);
    return report.exit_code;
  } catch (const zmq::error_t& e) {
    std::cerr << "marla-worker: cannot connect to " << options.learner << ": " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "marla-worker: " << e.what() << "\n";
    return 1;
  }
}
