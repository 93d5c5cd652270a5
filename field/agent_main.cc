// marla-agent: one agent of a deployed team. Thin main over RunAgent.
#include <spdlog/spdlog.h>

#include <CLI/CLI.hpp>
#include <iostream>
#include <optional>
#include <zmq.hpp>

#include "comparison/make_policy.h"
#include "env/config.h"
#include "field/agent.h"
#include "field/peer_endpoint.h"
#include "field/team_keys.h"
#include "process/command_line.h"
#include "process/quoted.h"
#include "process/stop_signal.h"
#include "wire/curve.h"

int main(int argc, char** argv) {
  CLI::App app{
      "marla-agent: one agent of a deployed team, a process of its own. Keeps its own posterior from the samples "
      "marla-field returns to it, hears its peers only through their messages (the scheme's symbols, 16-byte "
      "frames), and acts with --policy as `marla eval` would. Exits 0 when the field ends the run or on "
      "SIGINT/SIGTERM, 2 when the field refuses it for good or the config or policy is bad."};
  std::string config_path, policy_spec = "fusion:0.9";
  std::optional<uint64_t> seed;
  bool greedy = false;
  int64_t peer_deadline_ms = 200, field_silence_s = 30;
  marla::AgentOptions options;
  app.add_option("--config", config_path, "Experiment config (its env section is the scenario)")
      ->required()
      ->check(CLI::ExistingFile);
  app.add_option("--agent", options.agent, "This agent's index k, 0 .. K-1")->required();
  app.add_option("--field", options.field, "The field's endpoint, e.g. tcp://HOST:5560")->required();
  app.add_option("--policy", policy_spec,
                 "checkpoint:PATH (a learned actor, through Eigen) or a decentralized classical rule "
                 "(threshold:P, random:P, fusion:P, aif:P)")
      ->capture_default_str();
  app.add_option("--greedy", greedy, "With checkpoint:PATH, take the most likely action instead of sampling");
  marla::CheckpointPlay checkpoint_play;
  app.add_flag("--refit-observation-model", checkpoint_play.refit_observation_model,
               "Play a checkpoint that holds no peer-evidence increments (written before checkpoints carried them) "
               "on this build's fit for the scenario; without it such a checkpoint is refused");
  app.add_flag("--other-scenario", checkpoint_play.other_scenario,
               "Play a checkpoint on --config's scenario even where it is not the one it was trained on; the "
               "fields that differ are printed. Without it such a checkpoint is refused, naming them");
  app.add_option("--seed", seed, "Root seed of the policy's random streams (default: the config's seed)");
  app.add_option("--bind", options.bind, "Where this agent's peers send it their messages")->capture_default_str();
  app.add_option("--advertise", options.advertise,
                 "The endpoint peers are told to use, when --bind's is not reachable from them (default: --bind's)");
  app.add_option("--peer-deadline-ms", peer_deadline_ms,
                 "How long a round waits for each peer's message before counting it lost; keep it below the "
                 "field's --act-deadline-ms")
      ->capture_default_str()
      ->check(CLI::Range(1, 600000));
  app.add_option("--drop-incoming", options.drop_incoming,
                 "Drop injection: discard each arriving peer message with this probability (seeded)")
      ->check(CLI::Range(0.0, 1.0));
  app.add_option("--field-silence-s", field_silence_s, "Join the field again after this long without a word from it")
      ->capture_default_str()
      ->check(CLI::Range(1, 86400));
  marla::TeamKeyOptions keys;
  marla::AddTeamKeyOptions(app, keys, "CURVE: this agent's secret key file (marla keygen DIR/agent-K)",
                           "CURVE: directory with field.public and agent-0.public .. agent-(K-1).public");
  std::optional<double> channel_loss;
  app.add_option("--channel-loss", channel_loss,
                 "Set env.channel.loss (as `marla eval --channel-loss`): the scenario the policies are built for; "
                 "the deployed team's channel is the network (see marla-agent --drop-incoming)")
      ->check(CLI::Range(0.0, 1.0));
  if (const std::optional<int> status = marla::ParseCommandLine(app, argc, argv)) return *status;
  if (const std::string refusal = marla::InsecureBindRefusal("marla-agent", options.bind, keys); !refusal.empty()) {
    std::cerr << refusal << "\n";
    return 2;
  }
  if (!options.advertise.empty()) {
    if (const std::string problem = marla::PeerEndpointProblem(options.advertise); !problem.empty()) {
      std::cerr << "marla-agent: --advertise " << marla::Quoted(options.advertise) << " " << problem << "\n";
      return 2;
    }
  }
  // Before anything long (an aif:P policy or a peer-evidence scenario is fitted when made), so
  // SIGINT/SIGTERM stops the fit too.
  options.stop = &marla::InstallStopOnSignals();
  std::unique_ptr<marla::TeamPolicy> policy;
  try {
    marla::ExperimentConfig config = marla::LoadExperimentConfig(config_path);
    if (channel_loss) config.mutable_env()->mutable_channel()->set_loss(*channel_loss);
    options.spec = marla::MakeEnvSpec(config.env(), config_path);
    options.seed = seed.value_or(config.seed());
    if (options.agent < 0 || options.agent >= options.spec.num_agents) {
      throw marla::ConfigError("--agent " + std::to_string(options.agent) + " out of range 0.." +
                               std::to_string(options.spec.num_agents - 1) + " (" + config_path +
                               " has K = " + std::to_string(options.spec.num_agents) + ")");
    }
    if (!keys.secret_path.empty()) {
      options.curve_secret = marla::ReadSecretKey(keys.secret_path);
      options.field_public = marla::ReadPublicKey(keys.team_keys + "/field.public");
      options.agent_public = marla::ReadAgentPublicKeys(keys, options.spec.num_agents);
    }
    policy = marla::MakePolicy(policy_spec, options.spec, options.seed, greedy, checkpoint_play);
    if (!policy->decentralized()) throw marla::PolicySpecError(policy_spec + " is centralized: it cannot be deployed");
  } catch (const marla::Interrupted& e) {
    std::cerr << "marla-agent: " << e.what() << "\n";
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "marla-agent: " << e.what() << "\n";
    return 2;
  }
  options.peer_deadline = std::chrono::milliseconds(peer_deadline_ms);
  options.field_silence = std::chrono::seconds(field_silence_s);
  try {
    const marla::AgentReport report = marla::RunAgent(options, *policy);
    std::string refused;
    for (const auto& [reason, count] : report.refused) refused += " " + reason + "=" + std::to_string(count);
    spdlog::info(
        "agent {}: {} episodes, {} rounds; sent {} messages ({} bytes, {} bits each in the scheme); received {}, "
        "lost {}, dropped by injection {}, late {}, pushed out {} + {}; refused:{}; {} joins; {:.1f} us per decision: "
        "{}",
        options.agent, report.episodes, report.rounds, report.messages_sent, report.bytes_sent,
        options.spec.message_bits(), report.messages_received, report.lost, report.dropped_injected, report.late,
        report.evicted_unverified, report.evicted_future, refused.empty() ? " none" : refused, report.joins,
        report.decisions ? 1e6 * report.decision_seconds / report.decisions : 0.0, report.reason);
    if (report.exit_code != 0) std::cerr << "marla-agent: " << report.reason << "\n";
    return report.exit_code;
  } catch (const marla::Interrupted& e) {
    std::cerr << "marla-agent: " << e.what() << "\n";
    return 0;
  } catch (const zmq::error_t& e) {
    std::cerr << "marla-agent: cannot connect or bind: " << e.what() << "\n";
    return 2;
  } catch (const std::invalid_argument& e) {
    std::cerr << "marla-agent: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "marla-agent: " << e.what() << "\n";
    return 1;
  }
}
