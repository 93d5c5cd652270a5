#include "common/wire.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <memory>

#include "common/actor.h"
#include "rollout_worker/collector.h"
#include "tests/test_util.h"

namespace marla {
namespace {

using marla::testing::SpecFromText;

// A uniform-random actor (all weights zero) for the spec, built without the learner.
std::shared_ptr<const ActorNetwork> UniformActor(const EnvSpec& spec, uint64_t version) {
  ActorWeights weights;
  weights.set_policy_version(version);
  weights.set_observation_size(spec.observation_size());
  weights.set_num_actions(spec.num_actions());
  std::vector<float> w(static_cast<size_t>(spec.observation_size()) * spec.num_actions(), 0.0f);
  std::vector<float> b(static_cast<size_t>(spec.num_actions()), 0.0f);
  *weights.add_layer() = MakeDenseLayer(spec.observation_size(), spec.num_actions(), w.data(), b.data(), DenseLayer::LINEAR);
  return std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(weights));
}

class WireTest : public ::testing::Test {
 protected:
  WireTest() : spec_(SpecFromText("num_processes: 5")) {
    RolloutCollector collector(spec_, 8, 3);
    batch_ = collector.Collect(UniformActor(spec_, 7), 500);
    data_ = ToWire(batch_, 1);
  }
  // The reason a mutated copy is refused ("" if it is accepted).
  std::string Refusal(const std::function<void(TrajectoryData&)>& mutate, uint64_t version = 7) {
    TrajectoryData bad = data_;
    mutate(bad);
    auto error = CheckTrajectoryData(bad, spec_, version);
    return error ? *error : "";
  }
  EnvSpec spec_;
  TrajectoryBatch batch_;
  TrajectoryData data_;
};

TEST_F(WireTest, RoundTripKeepsEveryField) {
  ASSERT_FALSE(CheckTrajectoryData(data_, spec_, 7).has_value());
  std::string bytes = data_.SerializeAsString();
  TrajectoryData parsed;
  ASSERT_TRUE(parsed.ParseFromString(bytes));
  const TrajectoryBatch back = FromWire(parsed);
  EXPECT_EQ(back.observation, batch_.observation);
  EXPECT_EQ(back.state, batch_.state);
  EXPECT_EQ(back.legal, batch_.legal);
  EXPECT_EQ(back.action, batch_.action);
  EXPECT_EQ(back.agent, batch_.agent);
  EXPECT_EQ(back.log_prob, batch_.log_prob);
  EXPECT_EQ(back.reward, batch_.reward);
  EXPECT_EQ(back.last, batch_.last);
  EXPECT_EQ(back.episodes, batch_.episodes);
  EXPECT_EQ(back.bayes_risk_sum, batch_.bayes_risk_sum);
  EXPECT_EQ(back.policy_version, 7u);
  EXPECT_EQ(back.state_size, spec_.global_state_size());
}

TEST_F(WireTest, RefusesWhatCannotBeTrainedOnNamingTheField) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  struct Case {
    const char* field;
    std::function<void(TrajectoryData&)> mutate;
  };
  const std::vector<Case> cases = {
      {"observation_width", [](TrajectoryData& d) { d.set_observation_width(d.observation_width() + 1); }},
      {"num_actions", [](TrajectoryData& d) { d.set_num_actions(3); }},
      {"num_agents", [](TrajectoryData& d) { d.set_num_agents(3); }},
      {"policy_version", [](TrajectoryData& d) { d.set_policy_version(8); }},
      {"observation", [&](TrajectoryData& d) { d.set_observation(5, nan); }},
      {"observation", [](TrajectoryData& d) { d.mutable_observation()->RemoveLast(); }},
      {"state", [&](TrajectoryData& d) { d.set_state(0, inf); }},
      {"reward", [&](TrajectoryData& d) { d.set_reward(2, nan); }},
      {"log_prob", [&](TrajectoryData& d) { d.set_log_prob(1, -inf); }},
      {"log_prob", [](TrajectoryData& d) { d.set_log_prob(1, 0.5f); }},
      {"action", [](TrajectoryData& d) { d.set_action(0, 99); }},
      {"action", [](TrajectoryData& d) { d.set_action(0, -1); }},
      {"action", [](TrajectoryData& d) { d.clear_action(); }},
      {"agent", [](TrajectoryData& d) { d.set_agent(0, 2); }},
      {"legal", [](TrajectoryData& d) { d.mutable_legal()->push_back(1); }},
      {"legal", [](TrajectoryData& d) { (*d.mutable_legal())[0] = 7; }},
      {"last", [](TrajectoryData& d) { (*d.mutable_last())[d.last().size() - 1] = 0; }},
      {"episodes", [](TrajectoryData& d) { d.set_episodes(0); }},
      {"episode sums", [](TrajectoryData& d) { d.set_bayes_risk_sum(std::nan("")); }},
  };
  for (const auto& c : cases) {
    const std::string why = Refusal(c.mutate);
    EXPECT_EQ(why.rfind(c.field, 0), 0u) << "want a refusal naming " << c.field << ", got '" << why << "'";
  }
  // An action the legal mask forbids.
  const std::string why = Refusal([&](TrajectoryData& d) {
    (*d.mutable_legal())[static_cast<size_t>(d.action(0))] = 0;
  });
  EXPECT_NE(why.find("was not legal"), std::string::npos) << why;
}

TEST_F(WireTest, OlderPolicyVersionsAreTheModesBusinessNotTheChecks) {
  EXPECT_FALSE(CheckTrajectoryData(data_, spec_, 100).has_value());
}

}  // namespace
}  // namespace marla
