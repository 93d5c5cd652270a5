// `marla eval`: evaluates one policy, or a sweep of policies, on a scenario.
#ifndef MARLA_CLI_EVAL_COMMAND_H_
#define MARLA_CLI_EVAL_COMMAND_H_

#include <CLI/CLI.hpp>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "comparison/make_policy.h"

namespace marla {

struct EvalCommandOptions {
  std::string config_path;
  std::string policy = "threshold:0.99";
  std::string sweep;  // "threshold:0.9,0.95,fusion:0.99": a bare number keeps the previous kind
  int64_t episodes = 10000;
  std::optional<uint64_t> seed;
  std::optional<double> sampling_cost;
  std::optional<double> channel_loss;  // overrides env.channel.loss
  int envs = 256;
  std::string messages;               // --messages: the scheme's name, empty for the config's
  std::optional<int> evidence_bits;   // --evidence-bits
  std::optional<int> symbol_bits;     // --symbol-bits
  bool symbols_after_sample = false;  // --symbols-after-sample
  std::string json_path;
  std::string episode_risks_path;  // --episode-risks: each episode's Bayes risk per policy (CSV)
  bool greedy = false;
  CheckpointPlay checkpoint_play;  // --refit-observation-model, --other-scenario
  bool wide = false;               // every column of the table
  std::string paired_with;         // empty: paired differences against the best
};

// Registers the subcommand and its flags; `options` must outlive parsing.
CLI::App* AddEvalCommand(CLI::App& app, EvalCommandOptions& options);
// Runs it. Returns the process exit code (0 ok, 2 bad input); messages go to stderr.
int RunEvalCommand(const EvalCommandOptions& options);

}  // namespace marla

#endif  // MARLA_CLI_EVAL_COMMAND_H_
