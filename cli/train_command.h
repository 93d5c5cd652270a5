// `marla train`: trains MARLA on a scenario in this process and compares the result with the
// classical baselines on the same episodes. (The distributed learner + workers come next.)
#ifndef MARLA_CLI_TRAIN_COMMAND_H_
#define MARLA_CLI_TRAIN_COMMAND_H_

#include <CLI/CLI.hpp>
#include <optional>
#include <string>

namespace marla {

struct TrainCommandOptions {
  std::string config_path;
  std::string run_dir;
  std::string resume_dir;
  std::optional<uint64_t> steps;
  int64_t eval_episodes = 20000;
};

CLI::App* AddTrainCommand(CLI::App& app, TrainCommandOptions& options);
int RunTrainCommand(const TrainCommandOptions& options);

}  // namespace marla

#endif  // MARLA_CLI_TRAIN_COMMAND_H_
