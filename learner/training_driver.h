// TrainingDriver: the training half that both drivers share, the in-process trainer
// (cli/trainer.h, rollouts in this process) and marla-learner (learner/learner_server.h,
// rollouts on worker processes): batch in → one PPO update → a metrics.csv row → every
// runtime.checkpoint_every updates a checkpoint (best.ckpt chosen by BestCheckpoint, on the
// validation episodes when they are on) → weights out. It also validates the config (the one
// place training does), resumes from the run directory's latest checkpoint or applies
// ppo.warm_start, keeps the moving averages and the figures of metrics.prom, and writes
// final.ckpt. The rollouts, and when to train, are the caller's.
//
// Failures, the same in both drivers, chosen for runs of many hours:
//  - an update that fails (UpdateError) is undone and its batch dropped and counted;
//  - a periodic checkpoint that cannot be written (CheckpointError: a full disk) or an actor
//    the validator refuses (WeightsError) is logged as an error, counted in
//    checkpoint_failures, and training goes on with the old files intact: the next checkpoint
//    tries again, and dying would lose everything since the last one that was written;
//  - the final checkpoint's CheckpointError is thrown: it is the run's result.
#ifndef MARLA_LEARNER_TRAINING_DRIVER_H_
#define MARLA_LEARNER_TRAINING_DRIVER_H_

#include <chrono>
#include <cstdint>
#include <functional>
#include <limits>
#include <optional>
#include <string>

#include "env/env_spec.h"
#include "learner/ppo_learner.h"
#include "learner/run_directory.h"
#include "learner/run_metrics.h"
#include "learner/validation.h"
#include "marla/config.pb.h"
#include "marla/policy.pb.h"
#include "process/progress.h"
#include "wire/trajectory.h"

namespace marla {

// The effective training config: env, ppo and runtime validated (errors name `source`), the
// step budget applied, and the env's spec.
struct TrainingConfig {
  ExperimentConfig config;
  EnvSpec spec;
};
TrainingConfig ValidateTrainingConfig(const ExperimentConfig& config, const std::string& source,
                                      std::optional<uint64_t> total_steps = std::nullopt);

enum class LogLevel { kInfo, kWarning, kError };
// Where the driver's messages go (warm start, resume, validation, dropped updates, failed
// checkpoints). Empty: spdlog, as marla-learner logs.
using TrainingLog = std::function<void(LogLevel, const std::string&)>;

class DataParallelGroup;

struct TrainingDriverOptions {
  std::string run_dir;
  bool resume = false;                  // continue from run_dir's latest checkpoint
  std::optional<uint64_t> total_steps;  // overrides ppo.total_agent_steps
  std::string driver;                   // metrics.prom's driver label: "trainer" or "learner"
  TrainingLog log;
  // Called on the training thread, every ~100 ms, while a validation runs on a thread of its
  // own (BestCheckpoint::SaveCheckpoints). Empty: the training thread validates.
  std::function<void()> while_validating;
  // Data-parallel learner ranks (learner/learner_rank.h); not owned. nullptr: this process
  // alone. This driver is rank 0: it shares the config, its state and every batch.
  DataParallelGroup* ranks = nullptr;
};

// Where a batch came from, for its metrics.csv row and the checkpoint.
struct BatchOrigin {
  double policy_lag_mean = 0;  // versions between the acting policies and the trained one
  uint64_t policy_lag_max = 0;
  int workers = 1;
  // The in-process trainer's episode stream position, kept in checkpoints so a resumed run
  // plays the same episodes; none for marla-learner, whose workers get fresh streams.
  std::optional<uint64_t> next_episode;
};

struct TrainingCounters {
  uint64_t dropped_updates = 0, dropped_update_steps = 0;  // UpdateError: undone, batch dropped
  uint64_t checkpoint_failures = 0;                        // periodic checkpoints not written
};

class TrainingDriver {
 public:
  // Throws ConfigError for a bad config and CheckpointError for an unreadable or unwritable
  // run directory.
  TrainingDriver(const ExperimentConfig& config, TrainingDriverOptions options);

  const ExperimentConfig& config() const { return config_; }  // the effective config
  const EnvSpec& spec() const { return spec_; }
  const PpoConfig& ppo() const { return config_.ppo(); }
  const RuntimeConfig& runtime() const { return config_.runtime(); }
  uint64_t total_steps() const { return config_.ppo().total_agent_steps(); }
  bool done() const { return agent_steps_ >= total_steps(); }
  uint64_t agent_steps() const { return agent_steps_; }
  uint64_t episodes() const { return episodes_; }
  uint64_t updates() const { return updates_; }
  // The resumed checkpoint's episode stream position; 0 for a new run.
  uint64_t resumed_next_episode() const { return resumed_next_episode_; }
  uint64_t policy_version() const { return learner_.policy_version(); }
  ActorWeights ExportActor() const { return learner_.ExportActor(); }
  const TrainingCounters& counters() const { return counters_; }
  double risk_avg() const { return risk_avg_; }
  uint64_t metrics_write_failures() const { return run_dir_.metrics_write_failures(); }

  // Fits the scenario's observation model if this process has not yet (peer evidence only), then
  // starts the run's clock (wall seconds continue a resumed run's) and its throughput count.
  void StartClock();
  double wall_seconds() const;

  // One update on `batch`, its metrics row and, at the cadence, the checkpoints. False when the
  // update failed and the batch was dropped (the learner is as it was).
  bool Train(const TrajectoryBatch& batch, const BatchOrigin& origin);
  // Writes final.ckpt and returns its path. Throws CheckpointError.
  std::string SaveFinal(std::optional<uint64_t> next_episode);

  TrainProgress Progress(int workers) const;
  // metrics.prom's common figures; marla-learner adds its ingest counters before writing.
  RunMetricsSnapshot MetricsSnapshot(bool finished, int workers) const;
  bool MetricsFileDue() const { return metrics_file_.Due(); }
  void WriteMetricsFile(const RunMetricsSnapshot& snapshot) { metrics_file_.Write(snapshot); }

 private:
  using Clock = std::chrono::steady_clock;
  bool ranks_stopped_ = false;  // the other learner ranks were told the run ended
  TrainingDriver(TrainingConfig validated, TrainingDriverOptions options);
  // Loads the latest checkpoint (resume) or applies ppo.warm_start; returns the updates resumed.
  uint64_t ResumeOrWarmStart();
  void CheckResumedObservationModel(const Checkpoint& checkpoint, const std::string& path) const;
  Checkpoint Snapshot(std::optional<uint64_t> next_episode) const;
  void Log(LogLevel level, const std::string& message) const;
  void SaveCheckpoints(std::optional<uint64_t> next_episode);

  TrainingDriverOptions options_;
  ExperimentConfig config_;
  EnvSpec spec_;
  PpoLearner learner_;
  uint64_t agent_steps_ = 0, episodes_ = 0, updates_ = 0, resumed_next_episode_ = 0, steps_at_start_ = 0;
  double wall_offset_ = 0;
  double resumed_best_risk_ = std::numeric_limits<double>::infinity();
  RunDirectory run_dir_;
  BestCheckpoint best_checkpoint_;
  RunMetricsFile metrics_file_;
  Clock::time_point start_ = Clock::now();
  double risk_avg_ = 0, error_avg_ = 0;
  bool have_avg_ = false;
  std::optional<MetricsRow> last_row_;
  TrainingCounters counters_;
};

}  // namespace marla

#endif  // MARLA_LEARNER_TRAINING_DRIVER_H_
