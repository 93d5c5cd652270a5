#include "learner/expected_terminal_cost.h"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <stdexcept>
#include <vector>

#include "policies/actor.h"
#include "policies/observation_model.h"
#include "rollout_worker/collector.h"
#include "tests/random_actor.h"
#include "tests/test_util.h"

namespace marla {
namespace {

using marla::testing::SpecFromText;

// One episode of M = 3, K = 2 under LEARNED declarations: agent 0 samples once and declares 0
// from posterior (0.6, 0.3, 0.1); agent 1 declares 1 at once from (0.5, 0.25, 0.25).
TrajectoryBatch HandMadeEpisode(const EnvSpec& spec, int anomaly) {
  TrajectoryBatch batch;
  batch.observation_size = spec.observation_size();
  batch.num_actions = spec.num_actions();
  batch.num_agents = 2;
  auto step = [&](int agent, int action, std::vector<float> posterior, float reward, bool last) {
    posterior.resize(batch.observation_size, 0.0f);
    batch.observation.insert(batch.observation.end(), posterior.begin(), posterior.end());
    batch.action.push_back(action);
    batch.agent.push_back(agent);
    batch.reward.push_back(reward);
    batch.last.push_back(last ? 1 : 0);
    batch.anomaly.push_back(anomaly);
  };
  step(0, 2, {1 / 3.0f, 1 / 3.0f, 1 / 3.0f}, -0.02f, false);
  step(0, 3 + 0, {0.6f, 0.3f, 0.1f}, -1.0f, true);
  step(1, 3 + 1, {0.5f, 0.25f, 0.25f}, -1.01f, true);
  batch.episodes = 1;
  return batch;
}

TEST(ExpectedTerminalCostTest, ReplacesTheRealisedCostByItsExpectationUnderThePooledPosterior) {
  const EnvSpec spec = SpecFromText("num_processes: 3 declaration: LEARNED terminal_cost: [0, 1, 2]");
  // Pooled posterior: (0.3, 0.075, 0.025) normalised = (0.75, 0.1875, 0.0625). Agent 0 declared
  // 0 and agent 1 declared 1, so J is 1 if the anomaly is 0 or 1 and 2 if it is 2:
  // E[J] = 0.75 + 0.1875 + 2 * 0.0625 = 1.0625.
  for (int anomaly : {0, 2}) {
    const TrajectoryBatch batch = HandMadeEpisode(spec, anomaly);
    std::vector<float> reward = batch.reward;
    EXPECT_EQ(ReplaceTerminalCostsByExpectation(spec, batch, reward), 1);
    const double realised = anomaly == 2 ? 2.0 : 1.0;
    const double change = realised - 1.0625;
    EXPECT_FLOAT_EQ(reward[0], batch.reward[0]);  // a sampling step is untouched
    EXPECT_NEAR(reward[1], batch.reward[1] + change, 1e-6);
    EXPECT_NEAR(reward[2], batch.reward[2] + change, 1e-6);
  }
}

TEST(ExpectedTerminalCostTest, RefusesABatchThatIsNotWholeEpisodes) {
  const EnvSpec spec = SpecFromText("num_processes: 3 declaration: LEARNED terminal_cost: [0, 1, 2]");
  TrajectoryBatch batch = HandMadeEpisode(spec, 0);
  std::vector<float> reward = batch.reward;
  TrajectoryBatch cut = batch;
  for (auto* column : {&cut.action, &cut.agent, &cut.anomaly}) column->pop_back();
  cut.reward.pop_back();
  cut.last.pop_back();
  cut.observation.resize(cut.observation.size() - cut.observation_size);
  std::vector<float> cut_reward = cut.reward;
  EXPECT_THROW(ReplaceTerminalCostsByExpectation(spec, cut, cut_reward), std::invalid_argument);
  batch.agent[2] = 0;  // two trajectories of agent 0
  EXPECT_THROW(ReplaceTerminalCostsByExpectation(spec, batch, reward), std::invalid_argument);
  batch = HandMadeEpisode(spec, 0);
  batch.anomaly.clear();  // a critic without the anomaly still needs it here
  EXPECT_THROW(ReplaceTerminalCostsByExpectation(spec, batch, reward), std::invalid_argument);
}

// Rollouts of a random actor under a non-uniform prior: the expected terminal cost has the
// realised one's mean (within 4 standard errors of the paired difference) and less variance.
// Dropping the prior's correction or either agent's posterior biases the mean by far more.
void ExpectUnbiasedAndLessNoisy(const std::string& env_text) {
  const EnvSpec spec = SpecFromText(env_text);
  const auto actor =
      std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(testing::RandomLinearActor(spec, 5, 1.0, -1.0f)));
  RolloutCollector collector(WithObservationModel(spec), 64, 21);
  const TrajectoryBatch batch = collector.Collect(actor, 400000);
  std::vector<float> reward = batch.reward;
  ASSERT_EQ(ReplaceTerminalCostsByExpectation(spec, batch, reward), batch.episodes);
  // Per episode (agent 0's trajectory): realised and expected returns.
  double sum_d = 0, sum_d2 = 0, sum_r = 0, sum_r2 = 0, sum_e = 0, sum_e2 = 0;
  int64_t episodes = 0;
  double realised = 0, expected = 0;
  for (int64_t t = 0; t < batch.steps(); ++t) {
    if (batch.agent[t] != 0) continue;
    realised += batch.reward[t];
    expected += reward[t];
    if (!batch.last[t]) continue;
    const double d = realised - expected;
    sum_d += d;
    sum_d2 += d * d;
    sum_r += realised;
    sum_r2 += realised * realised;
    sum_e += expected;
    sum_e2 += expected * expected;
    ++episodes;
    realised = expected = 0;
  }
  ASSERT_EQ(episodes, batch.episodes);
  ASSERT_GT(episodes, 5000);
  const double n = static_cast<double>(episodes);
  const double mean_d = sum_d / n, sd_d = std::sqrt(sum_d2 / n - mean_d * mean_d);
  EXPECT_LT(std::abs(mean_d), 4 * sd_d / std::sqrt(n)) << "mean realised - expected return " << mean_d;
  const double var_r = sum_r2 / n - (sum_r / n) * (sum_r / n), var_e = sum_e2 / n - (sum_e / n) * (sum_e / n);
  EXPECT_LT(var_e, 0.8 * var_r);
}

TEST(ExpectedTerminalCostTest, IsUnbiasedAndLessNoisyUnderLearnedDeclarations) {
  ExpectUnbiasedAndLessNoisy(
      "num_processes: 4 prior: [0.4, 0.3, 0.2, 0.1] declaration: LEARNED terminal_cost: [0, 1, 3] "
      "sampling_cost: 0.02");
}

TEST(ExpectedTerminalCostTest, IsUnbiasedAndLessNoisyUnderTheArgmaxRule) {
  ExpectUnbiasedAndLessNoisy(
      "num_processes: 4 prior: [0.4, 0.3, 0.2, 0.1] declaration: ARGMAX_POSTERIOR terminal_cost: [0, 1, 3] "
      "sampling_cost: 0.02");
}

}  // namespace
}  // namespace marla
