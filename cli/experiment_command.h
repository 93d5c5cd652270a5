// `marla experiment --suite FILE --out DIR`: see cli/experiment.h.
#ifndef MARLA_CLI_EXPERIMENT_COMMAND_H_
#define MARLA_CLI_EXPERIMENT_COMMAND_H_

#include <CLI/CLI.hpp>

#include "cli/experiment.h"

namespace marla {

CLI::App* AddExperimentCommand(CLI::App& app, ExperimentOptions& options);

}  // namespace marla

#endif  // MARLA_CLI_EXPERIMENT_COMMAND_H_
