// `marla train`: trains MARLA on a scenario, then compares the result with the classical
// baselines on the same episodes. With --workers N it runs the distributed runtime on this
// machine (marla-learner + N marla-worker processes, cli/local_cluster.h); without, the whole
// loop runs in this process (cli/trainer.h).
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
  int workers = 0;  // 0: in-process
  int envs_per_worker = 0;
  int learner_ranks = 1;  // data-parallel marla-learner processes (with workers > 0)
};

CLI::App* AddTrainCommand(CLI::App& app, TrainCommandOptions& options);
int RunTrainCommand(const TrainCommandOptions& options);

}  // namespace marla

#endif  // MARLA_CLI_TRAIN_COMMAND_H_
