// `marla render`: one episode of a policy step by step, as the paper's Fig. 3: per agent, the
// posterior of every process over time, the action of every step and the noisy measurements.
// Writes DIR/episode.csv (one row per agent and step) and DIR/episode.json (the scenario, the
// anomaly, the declarations and the episode's cost), then draws DIR/episode.{png,svg} with
// reports/render.py.
#ifndef MARLA_CLI_RENDER_COMMAND_H_
#define MARLA_CLI_RENDER_COMMAND_H_

#include <CLI/CLI.hpp>
#include <cstdint>
#include <optional>
#include <string>

namespace marla {

struct RenderCommandOptions {
  std::string config_path, policy = "threshold:0.99", out_dir;
  std::optional<uint64_t> seed;
  int64_t episode = 0;
  bool greedy = false, draw = true;
};

CLI::App* AddRenderCommand(CLI::App& app, RenderCommandOptions& options);
int RunRenderCommand(const RenderCommandOptions& options);

}  // namespace marla

#endif  // MARLA_CLI_RENDER_COMMAND_H_
