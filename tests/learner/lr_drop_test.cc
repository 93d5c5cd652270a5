// ppo.lr_drop_fraction: the rate falls once a batch's team does better than stopping at once,
// and the learner remembers that it fell (in checkpoints, and across an update that is undone).
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <limits>
#include <memory>
#include <optional>
#include <vector>

#include "env/config.h"
#include "learner/ppo_learner.h"
#include "learner/ppo_math.h"
#include "policies/actor.h"
#include "policies/observation_model.h"
#include "rollout_worker/collector.h"
#include "tests/test_util.h"

namespace marla {
namespace {

using marla::testing::SpecFromText;

TEST(LrDropTest, TheRiskOfStoppingAtOnceIsTheRiskOfThePriorsGuess) {
  EXPECT_NEAR(StopAtOnceRisk(SpecFromText("num_processes: 10 terminal_cost: [0, 1, 2]")), 1.8, 1e-12);
  EXPECT_NEAR(StopAtOnceRisk(SpecFromText("num_processes: 15 terminal_cost: [0, 1, 2]")), 2.0 * 14 / 15, 1e-12);
  EXPECT_NEAR(StopAtOnceRisk(SpecFromText("num_processes: 4 terminal_cost: [0.5, 1, 3]")), 0.25 * 0.5 + 0.75 * 3,
              1e-12);
}

TEST(LrDropTest, FiresOnTheBatchsMeanRiskAgainstStoppingAtOnce) {
  PpoConfig ppo;  // lr_drop_risk 0.75: fires below 0.75 of the stop-at-once risk
  // Two agent trajectories, of 3 and 2 steps, whose returns are -1.0 and -0.4: mean risk 0.7.
  const std::vector<float> reward{-0.25f, -0.25f, -0.5f, -0.2f, -0.2f};
  const std::vector<uint8_t> last{0, 0, 1, 0, 1};
  EXPECT_FALSE(TeamBeatsStoppingAtOnce(ppo, 1.0, reward, last));  // lr_drop_fraction 1: off
  ppo.set_lr_drop_fraction(0.5);
  EXPECT_TRUE(TeamBeatsStoppingAtOnce(ppo, 1.0, reward, last));   // 0.7 < 0.75
  EXPECT_FALSE(TeamBeatsStoppingAtOnce(ppo, 0.9, reward, last));  // 0.7 > 0.675
  ppo.set_lr_drop_risk(0.8);
  EXPECT_TRUE(TeamBeatsStoppingAtOnce(ppo, 0.9, reward, last));  // 0.7 < 0.72
  EXPECT_FALSE(TeamBeatsStoppingAtOnce(ppo, 0.9, std::vector<float>{}, std::vector<uint8_t>{}));
  EXPECT_FALSE(TeamBeatsStoppingAtOnce(ppo, 0.9, std::vector<float>{0, 0}, std::vector<uint8_t>{0, 0}));
  EXPECT_FALSE(TeamBeatsStoppingAtOnce(ppo, 0.9, std::vector<float>{0}, std::vector<uint8_t>{0, 1}));
}

// Batches of the untrained actor, their rewards rewritten so that each agent trajectory's return
// is minus `risk` (on its last step): a team at that Bayes risk, to the trigger.
class LrDropLearnerTest : public ::testing::Test {
 protected:
  LrDropLearnerTest() : spec_(SpecFromText("num_processes: 5 terminal_cost: [0, 1, 2]")) {
    PpoLearner learner(spec_, Ppo(), 4);
    auto actor = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(learner.ExportActor()));
    RolloutCollector collector(WithObservationModel(spec_), 16, 9);
    const TrajectoryBatch batch = collector.Collect(actor, 1000);
    const double stop_at_once = StopAtOnceRisk(spec_);  // 1.6
    stopping_ = WithRisk(batch, stop_at_once);
    sampling_ = WithRisk(batch, 0.5 * stop_at_once);
  }
  static TrajectoryBatch WithRisk(TrajectoryBatch batch, double risk) {
    for (size_t i = 0; i < batch.reward.size(); ++i) batch.reward[i] = batch.last[i] ? static_cast<float>(-risk) : 0.f;
    return batch;
  }
  static PpoConfig Ppo() {
    PpoConfig ppo;
    ppo.set_batch_steps(1000);
    ppo.set_epochs(1);
    ppo.set_lr_drop_fraction(0.25);
    return ValidatedPpoConfig(ppo);
  }
  EnvSpec spec_;
  TrajectoryBatch stopping_, sampling_;
};

TEST_F(LrDropLearnerTest, TheRateFallsFromTheFirstGoodBatchAndStaysDown) {
  PpoLearner learner(spec_, Ppo(), 4);
  EXPECT_DOUBLE_EQ(learner.Update(stopping_, 0).lr, 1e-3);
  EXPECT_FALSE(learner.lr_dropped_at_version().has_value());
  EXPECT_DOUBLE_EQ(learner.Update(sampling_, 0).lr, 0.25e-3);
  EXPECT_EQ(learner.lr_dropped_at_version(), std::optional<uint64_t>(1));
  EXPECT_DOUBLE_EQ(learner.Update(stopping_, 0).lr, 0.25e-3);              // a bad batch later does not raise it
  EXPECT_EQ(learner.lr_dropped_at_version(), std::optional<uint64_t>(1));  // the first version, kept
}

TEST_F(LrDropLearnerTest, ACheckpointCarriesTheDrop) {
  PpoLearner dropping(spec_, Ppo(), 4);
  dropping.Update(sampling_, 0);
  Checkpoint dropped, not_dropped;
  dropping.SaveState(dropped);
  PpoLearner waiting(spec_, Ppo(), 4);
  waiting.Update(stopping_, 0);
  waiting.SaveState(not_dropped);
  EXPECT_FALSE(not_dropped.has_lr_dropped_at_version());

  // A learner that would not drop on a stop-at-once batch resumes at the lowered rate...
  PpoLearner resumed(spec_, Ppo(), 4);
  resumed.LoadState(dropped);
  EXPECT_EQ(resumed.lr_dropped_at_version(), std::optional<uint64_t>(0));
  EXPECT_DOUBLE_EQ(resumed.Update(stopping_, 0).lr, 0.25e-3);
  // ...and one that had dropped forgets it on loading a checkpoint from before the drop.
  resumed.LoadState(not_dropped);
  EXPECT_FALSE(resumed.lr_dropped_at_version().has_value());
  EXPECT_DOUBLE_EQ(resumed.Update(stopping_, 0).lr, 1e-3);
}

TEST_F(LrDropLearnerTest, AnUndoneUpdateUndoesTheDrop) {
  PpoLearner dropping(spec_, Ppo(), 4);
  TrajectoryBatch poisoned = sampling_;  // its rewards still fire the drop; no minibatch is finite
  std::fill(poisoned.observation.begin(), poisoned.observation.end(), std::numeric_limits<float>::quiet_NaN());
  EXPECT_THROW(dropping.Update(poisoned, 0), UpdateError);
  EXPECT_FALSE(dropping.lr_dropped_at_version().has_value());
  EXPECT_DOUBLE_EQ(dropping.Update(sampling_, 0).lr, 0.25e-3);  // and it fires on the next good batch
  EXPECT_EQ(dropping.lr_dropped_at_version(), std::optional<uint64_t>(0));
}

}  // namespace
}  // namespace marla
