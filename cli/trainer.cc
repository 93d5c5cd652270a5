#include "cli/trainer.h"

#include <chrono>
#include <cstdio>
#include <limits>
#include <memory>
#include <vector>

#include "common/actor.h"
#include "common/checkpoint_file.h"
#include "common/config.h"
#include "common/rng.h"
#include "learner/ppo_learner.h"
#include "learner/ppo_math.h"
#include "learner/run_directory.h"
#include "learner/run_metrics.h"
#include "learner/validation.h"
#include "rollout_worker/collector.h"

namespace marla {

namespace {

constexpr uint64_t kRolloutStream = 0x2011;

}  // namespace

TrainReport TrainInProcess(const ExperimentConfig& config_in, const TrainOptions& options) {
  ExperimentConfig config = config_in;
  const EnvSpec spec = MakeEnvSpec(config.env(), "config");
  *config.mutable_ppo() = WithStepBudget(ValidatedPpoConfig(config.ppo(), "config"), options.total_steps);
  const PpoConfig& ppo = config.ppo();
  // The same checkpoint cadence as the distributed learner: runtime.checkpoint_every / keep.
  *config.mutable_runtime() = ValidatedRuntimeConfig(config.runtime(), "config");
  const RuntimeConfig& runtime = config.runtime();
  const uint64_t total = ppo.total_agent_steps();

  PpoLearner learner(spec, ppo, config.seed());
  TrainReport report;
  uint64_t next_episode = 0;
  double wall_offset = 0, best_risk = std::numeric_limits<double>::infinity();
  if (options.resume) {
    const Checkpoint checkpoint = ReadLatestCheckpoint(options.run_dir);
    learner.LoadState(checkpoint);
    report.agent_steps = checkpoint.agent_steps();
    report.episodes = checkpoint.episodes();
    report.updates = checkpoint.updates();
    next_episode = checkpoint.next_episode();
    wall_offset = checkpoint.wall_seconds();
    best_risk = ResumedBestRisk(checkpoint, config);
  }
  if (!options.resume) {
    const auto warm_start = std::chrono::steady_clock::now();
    if (auto imitation = WarmStart(learner, spec, ppo, config.seed())) {
      std::fprintf(stderr,
                   "warm start: imitated %s in %.1f s (cross-entropy %.3f -> %.3f, %.1f%% of actions matched)\n",
                   imitation->teacher.c_str(),
                   std::chrono::duration<double>(std::chrono::steady_clock::now() - warm_start).count(),
                   imitation->first_epoch_loss, imitation->last_epoch_loss, 100 * imitation->accuracy);
    }
  }
  RunDirectory run_dir(options.run_dir, options.resume, config, report.updates);
  BestCheckpoint best_checkpoint(spec, runtime, config.seed(), best_risk);

  RolloutCollector collector(spec, ppo.rollout_envs(), DeriveSeed(config.seed(), kRolloutStream),
                             static_cast<int64_t>(next_episode), ppo.reward_shaping());
  const auto start = std::chrono::steady_clock::now();
  auto wall = [&] {
    return wall_offset + std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  };

  auto snapshot = [&] {
    Checkpoint checkpoint;
    *checkpoint.mutable_config() = config;
    learner.SaveState(checkpoint);
    checkpoint.set_agent_steps(report.agent_steps);
    checkpoint.set_episodes(report.episodes);
    checkpoint.set_updates(report.updates);
    checkpoint.set_next_episode(static_cast<uint64_t>(collector.next_episode()));
    checkpoint.set_wall_seconds(wall());
    checkpoint.set_best_bayes_risk(best_checkpoint.best_risk());
    return checkpoint;
  };

  double risk_avg = 0, error_avg = 0;
  bool have_avg = false;
  const uint64_t steps_at_start = report.agent_steps;
  // <run_dir>/metrics.prom for node_exporter's textfile collector (learner/run_metrics.h): at
  // the start, after an update when a few seconds have passed, and at the end.
  RunMetricsFile metrics_file(options.run_dir);
  std::optional<MetricsRow> last_row;
  auto write_metrics_file = [&](bool finished) {
    RunMetricsSnapshot prom;
    prom.driver = "trainer";
    prom.progress = {
        report.agent_steps, total, report.episodes, report.updates, learner.policy_version(), wall(), 0.0, risk_avg,
        error_avg,          1};
    if (const auto& v = best_checkpoint.last_validation()) {
      prom.progress.validation_risk = v->bayes_risk.mean;
      prom.progress.best_validation_risk = best_checkpoint.best_risk();
    }
    prom.last_update = last_row;
    prom.dropped_updates = report.dropped_updates;
    prom.metrics_write_failures = run_dir.metrics_write_failures();
    prom.finished = finished;
    metrics_file.Write(prom);
  };
  write_metrics_file(false);
  while (report.agent_steps < total) {
    if (options.stop && options.stop->load()) {
      report.stopped_early = true;
      break;
    }
    auto actor = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(learner.ExportActor()));
    const TrajectoryBatch batch = collector.Collect(actor, ppo.batch_steps());
    UpdateStats stats;
    try {
      stats = learner.Update(batch, report.agent_steps);
    } catch (const UpdateError& e) {  // the learner is as it was: drop the batch, go on
      ++report.dropped_updates;
      std::fprintf(stderr, "%s: batch of %lld agent-steps dropped\n", e.what(), static_cast<long long>(batch.steps()));
      continue;
    }
    report.agent_steps += static_cast<uint64_t>(batch.steps());
    report.episodes += static_cast<uint64_t>(batch.episodes);
    ++report.updates;
    const double risk = batch.bayes_risk_sum / batch.episodes;
    const double error = batch.wrong_sum / (static_cast<double>(batch.episodes) * spec.num_agents);
    const double ass = batch.samples_sum / (static_cast<double>(batch.episodes) * spec.num_agents);
    risk_avg = have_avg ? 0.8 * risk_avg + 0.2 * risk : risk;
    error_avg = have_avg ? 0.8 * error_avg + 0.2 * error : error;
    have_avg = true;
    const double secs = wall();
    MetricsRow row{report.updates, report.agent_steps, report.episodes, secs, risk, error, ass, stats};
    run_dir.AppendMetrics(row);
    last_row = row;
    if (metrics_file.Due()) write_metrics_file(false);
    if (report.updates % static_cast<uint64_t>(runtime.checkpoint_every()) == 0) {
      best_checkpoint.SaveCheckpoints(learner.ExportActor(), risk_avg, snapshot(), runtime.keep_checkpoints(), run_dir);
    }
    if (options.on_update) {
      const double run_secs = secs - wall_offset;
      TrainProgress progress{report.agent_steps,
                             total,
                             report.episodes,
                             report.updates,
                             learner.policy_version(),
                             secs,
                             run_secs > 0 ? (report.agent_steps - steps_at_start) / run_secs : 0.0,
                             risk_avg,
                             error_avg,
                             1};
      if (best_checkpoint.last_validation()) {
        progress.validation_risk = best_checkpoint.last_validation()->bayes_risk.mean;
        progress.best_validation_risk = best_checkpoint.best_risk();
      }
      options.on_update(progress);
    }
  }
  report.wall_seconds = wall();
  report.final_bayes_risk_avg = risk_avg;
  report.final_checkpoint = run_dir.SaveFinal(snapshot());
  write_metrics_file(true);
  return report;
}

}  // namespace marla
