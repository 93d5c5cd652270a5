// TrainInProcess: the MARLA training loop in one process: collect complete episodes with the
// current actor (rollout_worker/collector.h) and hand them to the TrainingDriver
// (learner/training_driver.h), which updates, writes the metrics row and the checkpoints, and
// decides what a failed update or checkpoint means. marla-learner drives the same class with
// the rollouts on worker processes.
//
// Run directory: config.textproto (the effective config), metrics.csv (one row per update),
// checkpoints/ckpt-NNNNNNNN.ckpt (the last few), final.ckpt (at the end or on stop).
// Resuming continues the counters, the weights, the optimizer and the episode streams exactly.
#ifndef MARLA_CLI_TRAINER_H_
#define MARLA_CLI_TRAINER_H_

#include <atomic>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>

#include "marla/config.pb.h"
#include "process/progress.h"

namespace marla {

struct TrainOptions {
  std::string run_dir;
  std::optional<uint64_t> total_steps;      // overrides ppo.total_agent_steps
  bool resume = false;                      // continue from the run directory's last checkpoint
  const std::atomic<bool>* stop = nullptr;  // set by a signal handler: finish cleanly
  std::function<void(const TrainProgress&)> on_update;
};

struct TrainReport {
  uint64_t agent_steps = 0, episodes = 0, updates = 0;
  double wall_seconds = 0;
  double final_bayes_risk_avg = 0;
  std::string final_checkpoint;
  bool stopped_early = false;
  uint64_t dropped_updates = 0;      // updates that failed and were undone (UpdateError)
  uint64_t checkpoint_failures = 0;  // periodic checkpoints not written (logged; training went on)
};

// Throws ConfigError for a bad config, CheckpointError when the run directory cannot be read or
// created or final.ckpt cannot be written.
TrainReport TrainInProcess(const ExperimentConfig& config, const TrainOptions& options);

}  // namespace marla

#endif  // MARLA_CLI_TRAINER_H_
