// marla-field: the environment's side of a deployed team. Thin main over RunField.
#include <spdlog/spdlog.h>

#include <CLI/CLI.hpp>
#include <iostream>
#include <optional>
#include <zmq.hpp>

#include "env/config.h"
#include "field/field_server.h"
#include "field/replay.h"
#include "field/results_file.h"
#include "field/team_keys.h"
#include "process/command_line.h"
#include "process/stop_signal.h"
#include "wire/curve.h"

int main(int argc, char** argv) {
  CLI::App app{
      "marla-field: serves the samples of the M processes to a deployed team of marla-agent processes, "
      "from the simulator's episode streams (episode n of --seed is the episode `marla eval --seed` plays), "
      "paces the rounds, and scores every episode into --results. Exits 0 when every episode is played, "
      "2 when the team cannot be formed, the config is bad or --results belongs to another run."};
  std::string config_path, results;
  std::optional<uint64_t> seed;
  marla::FieldOptions options;
  int64_t act_deadline_ms = 2000, join_timeout_s = 60, rejoin_wait_ms = 2000;
  app.add_option("--config", config_path, "Experiment config (its env section is the scenario)")
      ->required()
      ->check(CLI::ExistingFile);
  app.add_option("--seed", seed, "Root seed of the episodes (default: the config's seed)");
  app.add_option("--episodes", options.episodes, "Episodes to play (default 1000; with --replay, all of the file's)")
      ->check(CLI::Range(int64_t{1}, int64_t{1} << 31));
  app.add_option("--bind", options.bind, "Endpoint the agents connect to (tcp://127.0.0.1:* picks a free port)")
      ->capture_default_str();
  app.add_option("--results", options.results_path,
                 "CSV with one row per episode: episode, anomaly, rounds, total_samples, wrong, bayes_risk, then "
                 "per agent samples_k, declaration_k (-3: none), out_k (left before the end). Each row is flushed "
                 "as its episode ends; an existing file is resumed (its episodes are not played again), and refused "
                 "if it was written for another team, --seed or --replay");
  app.add_option("--metrics", options.metrics_path,
                 "Prometheus text file of the field's counters and gauges (episodes, rounds, timeouts, refused "
                 "frames, seats, Bayes risk so far), replaced atomically every 2 s and at the end, for "
                 "node_exporter's textfile collector (docs/metrics.md); its name should end in .prom");
  app.add_option("--act-deadline-ms", act_deadline_ms,
                 "An active agent that has not acted this long after a round began is out of the episode; "
                 "keep it above the agents' --peer-deadline-ms, or a peer waiting for a lost message is put out too")
      ->capture_default_str()
      ->check(CLI::Range(1, 600000));
  app.add_option("--join-timeout-s", join_timeout_s, "How long to wait for all agents before the first episode")
      ->capture_default_str()
      ->check(CLI::Range(1, 86400));
  app.add_option("--rejoin-wait-ms", rejoin_wait_ms,
                 "Before each later episode, how long to wait for an agent whose seat is empty")
      ->capture_default_str()
      ->check(CLI::Range(0, 600000));
  std::optional<double> channel_loss;
  app.add_option("--channel-loss", channel_loss,
                 "Set env.channel.loss (as `marla eval --channel-loss`): the scenario the policies are built for; "
                 "the deployed team's channel is the network (see marla-agent --drop-incoming)")
      ->check(CLI::Range(0.0, 1.0));
  marla::TeamKeyOptions keys;
  marla::AddTeamKeyOptions(
      app, keys, "CURVE: the field's secret key file (marla keygen DIR/field)",
      "CURVE: directory with agent-0.public .. agent-(K-1).public; only those agents are admitted");
  std::string replay_path;
  app.add_option("--replay", replay_path,
                 "Serve recorded observations instead of the simulator's: CSV with the header "
                 "episode,anomaly,agent,step,process,value (the step-th sample of agent in episode, if it samples "
                 "process); plays the file's episodes (at most --episodes)")
      ->check(CLI::ExistingFile);
  if (const std::optional<int> status = marla::ParseCommandLine(app, argc, argv)) return *status;
  if (const std::string refusal = marla::InsecureBindRefusal("marla-field", options.bind, keys); !refusal.empty()) {
    std::cerr << refusal << "\n";
    return 2;
  }
  try {
    marla::ExperimentConfig config = marla::LoadExperimentConfig(config_path);
    if (channel_loss) config.mutable_env()->mutable_channel()->set_loss(*channel_loss);
    options.spec = marla::MakeEnvSpec(config.env(), config_path);
    options.seed = seed.value_or(config.seed());
    if (!keys.secret_path.empty()) {
      options.curve_secret = marla::ReadSecretKey(keys.secret_path);
      options.agent_public = marla::ReadAgentPublicKeys(keys, options.spec.num_agents);
      options.allowed.insert(options.agent_public.begin(), options.agent_public.end());
    }
  } catch (const marla::KeyError& e) {
    std::cerr << "marla-field: " << e.what() << "\n";
    return 2;
  } catch (const marla::ConfigError& e) {
    std::cerr << "marla-field: " << e.what() << "\n";
    return 2;
  }
  std::optional<marla::ReplaySource> replay;
  if (!replay_path.empty()) {
    try {
      replay = marla::ReplaySource::Load(replay_path, options.spec);
    } catch (const marla::ReplayError& e) {
      std::cerr << "marla-field: " << e.what() << "\n";
      return 2;
    }
    options.replay = &*replay;
    if (app.count("--episodes") == 0) options.episodes = static_cast<int64_t>(replay->episodes().size());
  }
  options.act_deadline = std::chrono::milliseconds(act_deadline_ms);
  options.join_timeout = std::chrono::seconds(join_timeout_s);
  options.rejoin_wait = std::chrono::milliseconds(rejoin_wait_ms);
  options.stop = &marla::InstallStopOnSignals();
  options.on_bound = [](const std::string& endpoint) { std::cout << "field endpoint " << endpoint << std::endl; };
  try {
    const marla::FieldReport report = marla::RunField(options);
    const double rounds_per_s = report.seconds > 0 ? report.rounds / report.seconds : 0.0;
    spdlog::info(
        "field: {} episodes ({} of them resumed from --results), Bayes risk {:.4f} ± {:.4f}; {} rounds in {:.1f} s "
        "({:.0f} rounds/s); {} agent timeouts, "
        "{} refused, {} stale, {} joins, {} samples missing from the replay: {}",
        report.episodes, report.resumed, report.bayes_risk.mean, report.bayes_risk.ci95, report.rounds, report.seconds,
        rounds_per_s, report.agent_timeouts, report.refused, report.stale, report.joins, report.replay_missing,
        report.reason);
    if (report.exit_code != 0) std::cerr << "marla-field: " << report.reason << "\n";
    return report.exit_code;
  } catch (const marla::ResultsFileError& e) {
    std::cerr << "marla-field: " << e.what() << "\n";
    return 2;
  } catch (const zmq::error_t& e) {
    std::cerr << "marla-field: cannot bind " << options.bind << ": " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "marla-field: " << e.what() << "\n";
    return 1;
  }
}
