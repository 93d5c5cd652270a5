#include "rollout_worker/collector.h"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <vector>

#include "policies/actor.h"
#include "policies/observation_model.h"
#include "tests/random_actor.h"
#include "tests/test_util.h"

namespace marla {
namespace {

using marla::testing::SpecFromText;

// A one-layer MLP actor with seeded random weights: it acts differently in different states
// and needs no learner (this binary does not link LibTorch).
std::shared_ptr<const ActorNetwork> RandomActor(const EnvSpec& spec, uint64_t seed) {
  // Stop bias -2: episodes of a few dozen steps, not one.
  return std::make_shared<const ActorNetwork>(
      ActorNetwork::FromProto(testing::RandomLinearActor(spec, seed, 1.0, -2.0f)));
}

TEST(CollectorTest, TrajectoriesAreCompleteAndRewardsSumToMinusTheRisk) {
  const EnvSpec spec = SpecFromText("num_processes: 4 layout: OVERLAP declaration: NOT_MINE sampling_cost: 0.05");
  RolloutCollector collector(WithObservationModel(spec), 16, 9);
  const TrajectoryBatch batch = collector.Collect(RandomActor(spec, 2), 3000);
  ASSERT_GE(batch.steps(), 3000);
  ASSERT_EQ(batch.last.back(), 1);
  double reward_sum = 0;
  int64_t trajectories = 0;
  for (int64_t i = 0; i < batch.steps(); ++i) {
    reward_sum += batch.reward[i];
    trajectories += batch.last[i];
    // Masking: every action taken was legal; processes outside the access set never sampled.
    ASSERT_TRUE(batch.legal[i * batch.num_actions + batch.action[i]]);
    if (batch.action[i] < 4) {
      ASSERT_TRUE(spec.can_sample(batch.agent[i], batch.action[i]));
    }
  }
  EXPECT_EQ(trajectories, batch.episodes * spec.num_agents);
  // Each agent's rewards add up to minus its episode's team risk.
  EXPECT_NEAR(reward_sum, -spec.num_agents * batch.bayes_risk_sum, 1e-3 * batch.episodes);
}

TEST(CollectorTest, ShapingShiftsEachTrajectoryByItsStartingPotentialOnly) {
  // Φ = −(1 − max posterior): every agent starts from the uniform prior, so potential-based
  // shaping adds exactly 1 − 1/M to each agent trajectory's reward sum, whatever it did.
  const EnvSpec spec = SpecFromText("num_processes: 5");
  const auto actor = RandomActor(spec, 2);
  RolloutCollector plain(WithObservationModel(spec), 16, 9),
      shaped(WithObservationModel(spec), 16, 9, 0, /*reward_shaping=*/1.0);
  const TrajectoryBatch a = plain.Collect(actor, 3000), b = shaped.Collect(actor, 3000);
  ASSERT_EQ(a.action, b.action);  // same streams, same actions: only the rewards differ
  double sum_a = 0, sum_b = 0;
  bool some_step_changed = false;
  for (int64_t i = 0; i < a.steps(); ++i) {
    sum_a += a.reward[i];
    sum_b += b.reward[i];
    some_step_changed |= std::abs(a.reward[i] - b.reward[i]) > 1e-4;
  }
  EXPECT_TRUE(some_step_changed);
  const double trajectories = static_cast<double>(a.episodes * spec.num_agents);
  EXPECT_NEAR(sum_b - sum_a, trajectories * (1.0 - 1.0 / 5), 1e-3 * trajectories);
}

}  // namespace
}  // namespace marla
