#include "learner/training_driver.h"

#include <spdlog/spdlog.h>

#include <string>
#include <utility>

#include "env/config.h"
#include "learner/learner_rank.h"
#include "learner/ppo_math.h"
#include "learner/warm_start.h"
#include "policies/actor.h"
#include "policies/observation_model.h"
#include "process/checkpoint_file.h"

namespace marla {

TrainingConfig ValidateTrainingConfig(const ExperimentConfig& config, const std::string& source,
                                      std::optional<uint64_t> total_steps) {
  TrainingConfig out{config, MakeEnvSpec(config.env(), source)};
  *out.config.mutable_ppo() = WithStepBudget(ValidatedPpoConfig(config.ppo(), source), total_steps);
  *out.config.mutable_runtime() = ValidatedRuntimeConfig(config.runtime(), source);
  return out;
}

TrainingDriver::TrainingDriver(const ExperimentConfig& config, TrainingDriverOptions options)
    : TrainingDriver(ValidateTrainingConfig(config, "config", options.total_steps), std::move(options)) {}

TrainingDriver::TrainingDriver(TrainingConfig validated, TrainingDriverOptions options)
    : options_(std::move(options)),
      config_(std::move(validated.config)),
      spec_(std::move(validated.spec)),
      learner_(spec_, config_.ppo(), config_.seed()),
      run_dir_(options_.run_dir, options_.resume, config_, ResumeOrWarmStart()),
      best_checkpoint_(spec_, config_.runtime(), config_.seed(), resumed_best_risk_),
      metrics_file_(options_.run_dir) {
  if (options_.ranks != nullptr) {
    ShareConfig(*options_.ranks, config_);
    learner_.SetDataParallel(options_.ranks);
    Log(LogLevel::kInfo, fmt::format("{} learner ranks joined", options_.ranks->ranks()));
  }
}

// The run's envs observe through this build's fit for the scenario; a run resumed on another
// (the fit changed since the checkpoint was written) would train its actor on other inputs.
void TrainingDriver::CheckResumedObservationModel(const Checkpoint& checkpoint, const std::string& path) const {
  if (!spec_.has_peer_evidence() || checkpoint.observation_model().peer_evidence_stay_size() == 0) return;
  const std::string difference =
      PeerEvidenceDifference(ObservedPeerEvidence(spec_), *PeerEvidenceModelFromProto(checkpoint.observation_model()));
  if (!difference.empty()) {
    throw CheckpointError("cannot resume " + path +
                          ": it was trained on other peer-evidence increments than this build fits for the "
                          "scenario (" +
                          difference + "); start a new run, warm-started from it");
  }
}

uint64_t TrainingDriver::ResumeOrWarmStart() {
  if (options_.resume) {
    std::string path, skipped;
    const Checkpoint checkpoint = ReadLatestCheckpoint(options_.run_dir, &path, &skipped);
    if (!skipped.empty()) Log(LogLevel::kWarning, "skipped unreadable checkpoints: " + skipped);
    CheckResumedObservationModel(checkpoint, path);
    learner_.LoadState(checkpoint);
    agent_steps_ = checkpoint.agent_steps();
    episodes_ = checkpoint.episodes();
    updates_ = checkpoint.updates();
    resumed_next_episode_ = checkpoint.next_episode();
    wall_offset_ = checkpoint.wall_seconds();
    resumed_best_risk_ = ResumedBestRisk(checkpoint, config_);
    Log(LogLevel::kInfo, fmt::format("resumed from {}: {} agent-steps, {} updates, policy v{}", path, agent_steps_,
                                     updates_, learner_.policy_version()));
    return updates_;
  }
  const auto warm_start = Clock::now();
  if (auto imitation = WarmStart(learner_, spec_, config_.ppo(), config_.seed())) {
    Log(LogLevel::kInfo,
        fmt::format("warm start: imitated {} in {:.1f} s (cross-entropy {:.3f} -> {:.3f}, {:.1f}% of actions matched)",
                    imitation->teacher, std::chrono::duration<double>(Clock::now() - warm_start).count(),
                    imitation->first_epoch_loss, imitation->last_epoch_loss, 100 * imitation->accuracy));
  }
  return 0;
}

void TrainingDriver::Log(LogLevel level, const std::string& message) const {
  if (options_.log) {
    options_.log(level, message);
  } else if (level == LogLevel::kInfo) {
    spdlog::info("{}", message);
  } else if (level == LogLevel::kWarning) {
    spdlog::warn("{}", message);
  } else {
    spdlog::error("{}", message);
  }
}

void TrainingDriver::StartClock() {
  // The scenario's observation model, which the first checkpoint records, is fitted now (once per
  // process, about a second at M = 10) rather than inside the first checkpoint's update.
  if (spec_.has_peer_evidence()) ObservedPeerEvidence(spec_);
  start_ = Clock::now();
  steps_at_start_ = agent_steps_;
}

double TrainingDriver::wall_seconds() const {
  return wall_offset_ + std::chrono::duration<double>(Clock::now() - start_).count();
}

bool TrainingDriver::Train(const TrajectoryBatch& batch, const BatchOrigin& origin) {
  UpdateStats stats;
  try {
    if (options_.ranks != nullptr) ShareBatch(*options_.ranks, batch, agent_steps_);
    const bool dropped_before = learner_.lr_dropped_at_version().has_value();
    stats = learner_.Update(batch, agent_steps_);
    if (!dropped_before && learner_.lr_dropped_at_version()) {
      Log(LogLevel::kInfo,
          fmt::format("the team beats stopping at once: learning rate x {} from update {} (ppo.lr_drop_fraction)",
                      config_.ppo().lr_drop_fraction(), updates_ + 1));
    }
  } catch (const UpdateError& e) {  // the learner is as it was before the update
    ++counters_.dropped_updates;
    counters_.dropped_update_steps += batch.steps();
    Log(LogLevel::kError, fmt::format("{}: batch of {} agent-steps dropped", e.what(), batch.steps()));
    return false;
  } catch (const DataParallelError& e) {
    // Another rank is gone and the learner is as it was before this batch: every update so far
    // goes into a final checkpoint, so that --resume loses only the batch in flight. The group
    // is broken, so no stop is shared with it.
    ++counters_.dropped_updates;
    counters_.dropped_update_steps += batch.steps();
    ranks_stopped_ = true;
    try {
      SaveFinal(origin.next_episode);
      Log(LogLevel::kError,
          fmt::format("{}: final checkpoint at update {}, the batch in flight ({} agent-steps) dropped", e.what(),
                      updates_, batch.steps()));
    } catch (const std::exception& save) {
      Log(LogLevel::kError, fmt::format("{}; the final checkpoint failed: {}", e.what(), save.what()));
    }
    throw;
  }
  if (options_.ranks != nullptr) CheckRanksAgree(*options_.ranks, learner_, learner_.policy_version());
  agent_steps_ += static_cast<uint64_t>(batch.steps());
  episodes_ += static_cast<uint64_t>(batch.episodes);
  ++updates_;
  const double episodes = static_cast<double>(batch.episodes);
  const double risk = batch.bayes_risk_sum / episodes;
  const double error = batch.wrong_sum / (episodes * spec_.num_agents);
  risk_avg_ = have_avg_ ? 0.8 * risk_avg_ + 0.2 * risk : risk;
  error_avg_ = have_avg_ ? 0.8 * error_avg_ + 0.2 * error : error;
  have_avg_ = true;
  MetricsRow row{
      updates_, agent_steps_, episodes_, wall_seconds(), risk, error, batch.samples_sum / (episodes * spec_.num_agents),
      stats};
  row.policy_lag_mean = origin.policy_lag_mean;
  row.policy_lag_max = origin.policy_lag_max;
  row.workers = origin.workers;
  run_dir_.AppendMetrics(row);
  last_row_ = row;
  if (updates_ % static_cast<uint64_t>(runtime().checkpoint_every()) == 0) SaveCheckpoints(origin.next_episode);
  return true;
}

void TrainingDriver::SaveCheckpoints(std::optional<uint64_t> next_episode) {
  bool best = false;
  try {
    best = best_checkpoint_.SaveCheckpoints(learner_.ExportActor(), risk_avg_, Snapshot(next_episode),
                                            runtime().keep_checkpoints(), run_dir_, options_.while_validating);
  } catch (const WeightsError& e) {  // cannot happen for the learner's own actor; never fatal
    ++counters_.checkpoint_failures;
    Log(LogLevel::kError, std::string("validation: ") + e.what());
  } catch (const CheckpointError& e) {  // e.g. a full disk: keep training, keep the old files
    ++counters_.checkpoint_failures;
    Log(LogLevel::kError, e.what());
  }
  if (const auto& v = best_checkpoint_.last_validation(); v && best_checkpoint_.validating()) {
    std::string paired;
    if (const auto& d = best_checkpoint_.last_paired()) {
      paired = fmt::format(", minus best.ckpt {:+.4f} ± {:.4f} paired", d->mean, d->ci95);
    }
    Log(LogLevel::kInfo, fmt::format("validation at update {}: Bayes risk {:.4f} ± {:.4f}{}{}", updates_,
                                     v->bayes_risk.mean, v->bayes_risk.ci95, paired, best ? " (best so far)" : ""));
  }
}

Checkpoint TrainingDriver::Snapshot(std::optional<uint64_t> next_episode) const {
  Checkpoint checkpoint;
  *checkpoint.mutable_config() = config_;
  learner_.SaveState(checkpoint);
  *checkpoint.mutable_observation_model() = ObservationModelOf(spec_);
  checkpoint.set_agent_steps(agent_steps_);
  checkpoint.set_episodes(episodes_);
  checkpoint.set_updates(updates_);
  if (next_episode) checkpoint.set_next_episode(*next_episode);
  checkpoint.set_wall_seconds(wall_seconds());
  checkpoint.set_best_bayes_risk(best_checkpoint_.best_risk());
  return checkpoint;
}

std::string TrainingDriver::SaveFinal(std::optional<uint64_t> next_episode) {
  const std::string path = run_dir_.SaveFinal(Snapshot(next_episode));
  if (options_.ranks != nullptr && !ranks_stopped_) {
    ranks_stopped_ = true;
    try {
      ShareStop(*options_.ranks);
    } catch (const DataParallelError& e) {
      Log(LogLevel::kWarning, e.what());
    }
  }
  return path;
}

TrainProgress TrainingDriver::Progress(int workers) const {
  const double run_seconds = std::chrono::duration<double>(Clock::now() - start_).count();
  TrainProgress progress{agent_steps_,
                         total_steps(),
                         episodes_,
                         updates_,
                         learner_.policy_version(),
                         wall_seconds(),
                         run_seconds > 0 ? (agent_steps_ - steps_at_start_) / run_seconds : 0.0,
                         risk_avg_,
                         error_avg_,
                         workers};
  if (const auto& v = best_checkpoint_.last_validation()) {
    progress.validation_risk = v->bayes_risk.mean;
    progress.best_validation_risk = best_checkpoint_.best_risk();
  }
  return progress;
}

RunMetricsSnapshot TrainingDriver::MetricsSnapshot(bool finished, int workers) const {
  RunMetricsSnapshot snapshot;
  snapshot.driver = options_.driver;
  snapshot.progress = Progress(workers);
  snapshot.progress.steps_per_second = 0.0;  // metrics.prom leaves rates to Prometheus
  snapshot.last_update = last_row_;
  snapshot.dropped_updates = counters_.dropped_updates;
  snapshot.metrics_write_failures = run_dir_.metrics_write_failures();
  snapshot.finished = finished;
  return snapshot;
}

}  // namespace marla
