#include "cli/trainer.h"

#include <cstdio>
#include <memory>

#include "env/rng.h"
#include "learner/training_driver.h"
#include "policies/actor.h"
#include "policies/observation_model.h"
#include "rollout_worker/collector.h"

namespace marla {

namespace {

constexpr uint64_t kRolloutStream = 0x2011;

// Next to the progress line on stderr, as the rest of `marla train` writes.
void LogToStderr(LogLevel, const std::string& message) { std::fprintf(stderr, "%s\n", message.c_str()); }

}  // namespace

TrainReport TrainInProcess(const ExperimentConfig& config, const TrainOptions& options) {
  TrainingDriver driver(config, {options.run_dir, options.resume, options.total_steps, "trainer", LogToStderr, {}});
  const PpoConfig& ppo = driver.ppo();
  RolloutCollector collector(WithObservationModel(driver.spec()), ppo.rollout_envs(),
                             DeriveSeed(driver.config().seed(), kRolloutStream),
                             static_cast<int64_t>(driver.resumed_next_episode()), ppo.reward_shaping());
  driver.StartClock();
  driver.WriteMetricsFile(driver.MetricsSnapshot(false, 1));
  TrainReport report;
  while (!driver.done()) {
    if (options.stop && options.stop->load()) {
      report.stopped_early = true;
      break;
    }
    auto actor = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(driver.ExportActor()));
    const TrajectoryBatch batch = collector.Collect(actor, ppo.batch_steps());
    BatchOrigin origin;
    origin.next_episode = static_cast<uint64_t>(collector.next_episode());
    if (!driver.Train(batch, origin)) continue;
    if (driver.MetricsFileDue()) driver.WriteMetricsFile(driver.MetricsSnapshot(false, 1));
    if (options.on_update) options.on_update(driver.Progress(1));
  }
  report.agent_steps = driver.agent_steps();
  report.episodes = driver.episodes();
  report.updates = driver.updates();
  report.wall_seconds = driver.wall_seconds();
  report.final_bayes_risk_avg = driver.risk_avg();
  report.final_checkpoint = driver.SaveFinal(static_cast<uint64_t>(collector.next_episode()));
  report.dropped_updates = driver.counters().dropped_updates;
  report.checkpoint_failures = driver.counters().checkpoint_failures;
  driver.WriteMetricsFile(driver.MetricsSnapshot(true, 1));
  return report;
}

}  // namespace marla
