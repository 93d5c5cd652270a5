// marla: the command-line entry point. Subcommands live in cli/*_command.cc.
#include <CLI/CLI.hpp>
#include <iostream>
#include <optional>

#include "cli/average_command.h"
#include "cli/eval_command.h"
#include "cli/experiment_command.h"
#include "cli/keygen_command.h"
#include "cli/render_command.h"
#include "cli/train_command.h"
#include "process/command_line.h"
#include "process/stop_signal.h"

int main(int argc, char** argv) {
  CLI::App app{
      "MARLA: decentralized active hypothesis testing. Teams of agents sample noisy processes, "
      "exchange short messages and declare which process is anomalous."};
  app.require_subcommand(1);
  marla::EvalCommandOptions eval_options;
  CLI::App* eval = marla::AddEvalCommand(app, eval_options);
  marla::TrainCommandOptions train_options;
  CLI::App* train = marla::AddTrainCommand(app, train_options);
  marla::ExperimentOptions experiment_options;
  CLI::App* experiment = marla::AddExperimentCommand(app, experiment_options);
  marla::RenderCommandOptions render_options;
  CLI::App* render = marla::AddRenderCommand(app, render_options);
  marla::AverageCommandOptions average_options;
  CLI::App* average = marla::AddAverageCommand(app, average_options);
  std::string key_path;
  CLI::App* keygen = marla::AddKeygenCommand(app, key_path);
  if (const std::optional<int> status = marla::ParseCommandLine(app, argc, argv)) return *status;
  try {
    if (eval->parsed()) return marla::RunEvalCommand(eval_options);
    if (train->parsed()) return marla::RunTrainCommand(train_options);
    if (experiment->parsed()) {
      experiment_options.stop = &marla::InstallStopOnSignals();
      return marla::RunExperiment(experiment_options);
    }
    if (render->parsed()) return marla::RunRenderCommand(render_options);
    if (keygen->parsed()) return marla::RunKeygenCommand(key_path);
    if (average->parsed()) return marla::RunAverageCommand(average_options);
  } catch (const marla::Interrupted& e) {
    std::cerr << "marla: " << e.what() << "\n";
    return 130;  // 128 + SIGINT: asked to stop before anything was done
  } catch (const std::exception& e) {
    std::cerr << "marla: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
