// `marla average`: one checkpoint whose actor is the mean of several checkpoints' actors
// (policies/actor_average.h), e.g. the last periodic checkpoints of a run. The result plays
// wherever a checkpoint does (`checkpoint:PATH` in `marla eval`, marla-agent, Python) but holds
// no LibTorch state: it cannot be resumed or warm-started from.
#ifndef MARLA_CLI_AVERAGE_COMMAND_H_
#define MARLA_CLI_AVERAGE_COMMAND_H_

#include <CLI/CLI.hpp>
#include <string>
#include <vector>

namespace marla {

struct AverageCommandOptions {
  std::vector<std::string> inputs;
  std::string out_path;
  int last = 0;  // 0: every input checkpoint
};

CLI::App* AddAverageCommand(CLI::App& app, AverageCommandOptions& options);
int RunAverageCommand(const AverageCommandOptions& options);

}  // namespace marla

#endif  // MARLA_CLI_AVERAGE_COMMAND_H_
