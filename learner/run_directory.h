// RunDirectory: what a training run leaves on disk, shared by the in-process trainer
// (`marla train` without workers) and marla-learner:
//   config.textproto          the effective config (written once, at the start of a new run)
//   metrics.csv               one row per PPO update (appended to on resume)
//   checkpoints/ckpt-N.ckpt   every few updates, the last few kept
//   best.ckpt                 the checkpoint with the lowest validation Bayes risk so far
//                             (runtime.validation_episodes > 0), else the lowest moving average
//                             of the training batches' Bayes risk
//   validation.csv            one row per validation (only when validation is on)
//   final.ckpt                at the end of the run or on a clean stop
// Every file is replaced atomically, so a crash never leaves a torn checkpoint.
#ifndef MARLA_LEARNER_RUN_DIRECTORY_H_
#define MARLA_LEARNER_RUN_DIRECTORY_H_

#include <cstdint>
#include <fstream>
#include <string>

#include "learner/ppo_learner.h"
#include "marla/config.pb.h"
#include "marla/policy.pb.h"

namespace marla {

struct MetricsRow {
  uint64_t update = 0, agent_steps = 0, episodes = 0;
  double wall_seconds = 0, bayes_risk = 0, error_rate = 0, avg_samples = 0;
  UpdateStats stats;
  double policy_lag_mean = 0;  // versions between the acting policy and the trained one
  uint64_t policy_lag_max = 0;
  int workers = 1;
};

// One validation of the current actor on the held-out episodes (learner/validation.h).
struct ValidationRow {
  uint64_t update = 0, agent_steps = 0;
  double wall_seconds = 0, bayes_risk = 0, bayes_risk_ci95 = 0, error_rate = 0, avg_samples = 0;
  bool best = false;  // the lowest so far: this checkpoint became best.ckpt
};

// runs/<config name>-<local time>, the default when the user names no run directory.
std::string DefaultRunDir(const ExperimentConfig& config);

// What a training command starts from, as both drivers (marla train, marla-learner) read it.
struct RunConfig {
  ExperimentConfig config;
  std::string run_dir;
  bool resume = false;
};

// With `resume_dir`: the config of its latest readable checkpoint, that directory, resume.
// Else the config file at `config_path`, its env, ppo and runtime sections validated (errors
// name the file), and `run_dir` or DefaultRunDir. Throws ConfigError or CheckpointError, and
// std::invalid_argument when neither a config nor a resume directory is given.
RunConfig LoadRunConfig(const std::string& config_path, const std::string& resume_dir, const std::string& run_dir);

class RunDirectory {
 public:
  // Creates the directory; a new run writes config.textproto and a fresh metrics.csv. A run
  // resumed from a checkpoint taken after `resumed_updates` updates drops the metrics rows of
  // later updates (written before a crash; they are trained again) and appends from there.
  // Throws CheckpointError when the directory or files cannot be written.
  RunDirectory(const std::string& dir, bool resume, const ExperimentConfig& config, uint64_t resumed_updates = 0);

  void AppendMetrics(const MetricsRow& row);
  void AppendValidation(const ValidationRow& row);  // creates validation.csv on first use
  // checkpoints/ckpt-<updates>.ckpt, pruning all but the newest `keep`.
  void SavePeriodic(const Checkpoint& checkpoint, int keep);
  void SaveBest(const Checkpoint& checkpoint);
  std::string best_path() const;                        // DIR/best.ckpt
  std::string SaveFinal(const Checkpoint& checkpoint);  // returns its path
  const std::string& path() const { return dir_; }
  // Rows of metrics.csv or validation.csv lost to failed writes.
  uint64_t metrics_write_failures() const { return metrics_write_failures_; }

 private:
  std::string dir_;
  bool resume_;
  uint64_t resumed_updates_;
  std::ofstream metrics_, validation_;
  uint64_t metrics_write_failures_ = 0;
};

}  // namespace marla

#endif  // MARLA_LEARNER_RUN_DIRECTORY_H_
