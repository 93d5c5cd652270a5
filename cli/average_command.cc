#include "cli/average_command.h"

#include <filesystem>
#include <iostream>
#include <map>

#include "policies/actor_average.h"
#include "process/checkpoint_file.h"

namespace marla {

namespace fs = std::filesystem;

CLI::App* AddAverageCommand(CLI::App& app, AverageCommandOptions& o) {
  CLI::App* cmd = app.add_subcommand(
      "average",
      "Write one checkpoint whose actor is the mean, weight by weight, of several checkpoints' actors of one "
      "run (stochastic weight averaging of its last checkpoints; docs/learning.md measures it). A run keeps "
      "more checkpoints with runtime { checkpoint_every: N keep_checkpoints: K }. The result plays as "
      "checkpoint:PATH but cannot be resumed.");
  cmd->add_option("INPUT", o.inputs,
                  "Checkpoint files, or run directories (their checkpoints/ckpt-*.ckpt and final.ckpt)")
      ->required();
  cmd->add_option("--out", o.out_path, "The checkpoint to write")->required();
  cmd->add_option("--last", o.last,
                  "Average only the N checkpoints with the most updates (0: all); a checkpoint held twice "
                  "(the same update count) counts once")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  return cmd;
}

namespace {

// Each input as the checkpoint files it names.
std::vector<std::string> CheckpointFiles(const std::vector<std::string>& inputs) {
  std::vector<std::string> files;
  for (const std::string& input : inputs) {
    if (!fs::is_directory(input)) {
      files.push_back(input);
      continue;
    }
    const size_t before = files.size();
    if (fs::exists(fs::path(input) / "final.ckpt")) files.push_back((fs::path(input) / "final.ckpt").string());
    for (std::string& file : PeriodicCheckpointFiles(input)) files.push_back(std::move(file));
    if (files.size() == before) throw CheckpointError("run directory " + input + " holds no checkpoint");
  }
  return files;
}

}  // namespace

int RunAverageCommand(const AverageCommandOptions& options) {
  // By update count, so the newest are last and a checkpoint held twice is read once.
  std::map<uint64_t, NamedCheckpoint> by_updates;
  for (const std::string& file : CheckpointFiles(options.inputs)) {
    Checkpoint checkpoint = ReadCheckpoint(file);
    const uint64_t updates = checkpoint.updates();
    by_updates.emplace(updates, NamedCheckpoint{file, std::move(checkpoint)});
  }
  while (options.last > 0 && by_updates.size() > static_cast<size_t>(options.last))
    by_updates.erase(by_updates.begin());
  std::vector<NamedCheckpoint> checkpoints;
  checkpoints.reserve(by_updates.size());
  for (auto& [updates, named] : by_updates) checkpoints.push_back(std::move(named));
  WriteCheckpoint(options.out_path, AverageCheckpoints(checkpoints));
  std::cout << "wrote " << options.out_path << ": the mean of " << checkpoints.size() << " actors (updates "
            << checkpoints.front().checkpoint.updates() << " to " << checkpoints.back().checkpoint.updates() << ")\n";
  return 0;
}

}  // namespace marla
