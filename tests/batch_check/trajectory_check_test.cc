#include "batch_check/trajectory_check.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <memory>
#include <random>

#include "policies/actor.h"
#include "policies/observation_model.h"
#include "rollout_worker/collector.h"
#include "tests/test_util.h"
#include "wire/wire.h"

namespace marla {
namespace {

using marla::testing::SpecFromText;

// An MLP actor with random weights (seeded) for the spec, built without the learner, so
// log-probabilities differ from action to action and a forged one shows.
std::shared_ptr<const ActorNetwork> RandomActor(const EnvSpec& spec, uint64_t version, uint32_t seed = 11) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal(0.0f, 0.7f);
  ActorWeights weights;
  weights.set_policy_version(version);
  weights.set_observation_size(spec.observation_size());
  weights.set_num_actions(spec.num_actions());
  auto layer = [&](int in, int out, DenseLayer::Activation activation) {
    std::vector<float> w(static_cast<size_t>(in) * out), b(static_cast<size_t>(out));
    for (float& v : w) v = normal(rng);
    for (float& v : b) v = normal(rng);
    *weights.add_layer() = MakeDenseLayer(in, out, w.data(), b.data(), activation);
  };
  layer(spec.observation_size(), 16, DenseLayer::TANH);
  layer(16, spec.num_actions(), DenseLayer::LINEAR);
  return std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(weights));
}

class WireTest : public ::testing::Test {
 protected:
  WireTest() : spec_(SpecFromText("num_processes: 5")), actor_(RandomActor(spec_, 7)) {
    RolloutCollector collector(WithObservationModel(spec_), 8, 3);
    batch_ = collector.Collect(actor_, 500);
    data_ = ToWire(batch_, 1);
    context_.current_version = 7;
    context_.behaviour = actor_.get();
  }
  // The refusal of a mutated copy ({"", ""} if it is accepted).
  BatchRefusal Refusal(const std::function<void(TrajectoryData&)>& mutate) {
    TrajectoryData bad = data_;
    mutate(bad);
    auto refusal = CheckTrajectoryData(bad, spec_, context_);
    return refusal ? *refusal : BatchRefusal{};
  }
  // Index of the first step that is (or is not) the last of its agent trajectory.
  int FirstStep(bool last) const {
    for (int t = 0; t < data_.action_size(); ++t) {
      if ((data_.last()[t] == 1) == last) return t;
    }
    return -1;
  }
  EnvSpec spec_;
  std::shared_ptr<const ActorNetwork> actor_;
  TrajectoryBatch batch_;
  TrajectoryData data_;
  BatchContext context_;
};

// A batch collected under each message scheme passes, and a received-message slot that no
// message could write is refused.
TEST(TrajectoryCheckSchemesTest, EverySchemesBatchPassesAndABadMessageSlotIsRefused) {
  for (const char* env : {"num_processes: 5 messages: QUANTIZED_EVIDENCE evidence_bits: 2",
                          "num_processes: 5 messages: LEARNED_SYMBOLS symbol_bits: 2",
                          "num_processes: 5 declaration: LEARNED messages: LEARNED_SYMBOLS symbol_bits: 3",
                          "num_processes: 5 num_agents: 3 messages: LEARNED_SYMBOLS symbol_bits: 3 "
                          "peer_sample_counts: true own_last_sample: true",
                          "num_processes: 5 messages: LEARNED_SYMBOLS symbol_bits: 3 symbols_after_sample: true "
                          "pooled_code_view: true"}) {
    SCOPED_TRACE(env);
    const EnvSpec spec = SpecFromText(env);
    const auto actor = RandomActor(spec, 7);
    RolloutCollector collector(WithObservationModel(spec), 8, 3);
    TrajectoryData data = ToWire(collector.Collect(actor, 500), 1);
    BatchContext context;
    context.current_version = 7;
    context.behaviour = actor.get();
    EXPECT_FALSE(CheckTrajectoryData(data, spec, context).has_value());
    if (spec.own_last_sample) {  // a ratio at a process not sampled last, in the first step's row
      TrajectoryData own = data;
      (*own.mutable_observation())[spec.observation_size() - 5] = 0.7f;
      const auto refusal = CheckTrajectoryData(own, spec, context);
      ASSERT_TRUE(refusal.has_value());
      EXPECT_EQ(refusal->reason, "observation_out_of_range");
    }
    if (spec.peer_sample_counts) {  // a count past 5 (50 symbols) no env writes
      TrajectoryData counted = data;
      (*counted.mutable_observation())[5 + spec.learned_symbols()] = 5.5f;
      const auto refusal = CheckTrajectoryData(counted, spec, context);
      ASSERT_TRUE(refusal.has_value());
      EXPECT_EQ(refusal->reason, "observation_out_of_range");
    }
    if (spec.has_pooled_code_view()) {  // a view past the clip no env writes
      TrajectoryData viewed = data;
      (*viewed.mutable_observation())[spec.observation_size() - 2] = 5.5f;
      const auto refusal = CheckTrajectoryData(viewed, spec, context);
      ASSERT_TRUE(refusal.has_value());
      EXPECT_EQ(refusal->reason, "observation_out_of_range");
    }
    (*data.mutable_observation())[5] = 0.5f;  // the first peer slot of the first step
    const auto refusal = CheckTrajectoryData(data, spec, context);
    ASSERT_TRUE(refusal.has_value());
    EXPECT_EQ(refusal->reason, "observation_out_of_range");
  }
}

// Under symbols_after_sample each sample is followed by its symbol step: an honest batch passes;
// a symbol step with a base action other than 0 is refused, and so is the batch read as a
// scenario whose symbols go with the actions.
TEST(TrajectoryCheckSchemesTest, UnderSymbolsAfterSampleEverySampleIsFollowedByItsSymbolStep) {
  const std::string body = "num_processes: 5 messages: LEARNED_SYMBOLS symbol_bits: 2 own_last_sample: true";
  const EnvSpec spec = SpecFromText(body + " symbols_after_sample: true");
  const auto actor = RandomActor(spec, 7);
  RolloutCollector collector(WithObservationModel(spec), 8, 3);
  const TrajectoryData data = ToWire(collector.Collect(actor, 500), 1);
  BatchContext context;
  context.current_version = 7;
  context.behaviour = actor.get();
  const auto honest = CheckTrajectoryData(data, spec, context);
  EXPECT_FALSE(honest.has_value()) << honest->reason << ": " << honest->detail;
  const int a_size = spec.num_actions(), base_actions = spec.base_actions();
  int symbol_steps = 0, first = -1;
  for (int t = 0; t < data.action_size(); ++t) {
    const bool symbol_phase = data.legal()[static_cast<size_t>(t) * a_size + 1] == 0 &&
                              data.legal()[static_cast<size_t>(t) * a_size + base_actions] == 1;
    symbol_steps += symbol_phase;
    if (symbol_phase && first < 0) first = t;
  }
  ASSERT_GE(first, 1);
  EXPECT_GT(symbol_steps, data.action_size() / 4);
  TrajectoryData forged = data;  // a symbol with base action 1, marked legal
  forged.set_action(first, forged.action(first) + 1);
  (*forged.mutable_legal())[static_cast<size_t>(first) * a_size + forged.action(first)] = 1;
  const auto refusal = CheckTrajectoryData(forged, spec, context);
  ASSERT_TRUE(refusal.has_value());
  EXPECT_EQ(refusal->reason, "invalid_batch");
  EXPECT_NE(refusal->detail.find("base action 0"), std::string::npos) << refusal->detail;
  EXPECT_TRUE(CheckTrajectoryData(data, SpecFromText(body), context).has_value());
}

TEST_F(WireTest, RoundTripKeepsEveryField) {
  ASSERT_FALSE(CheckTrajectoryData(data_, spec_, context_).has_value());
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
  const int sample_step = FirstStep(false), stop_step = FirstStep(true);
  ASSERT_GE(sample_step, 0);
  struct Case {
    const char* reason;
    const char* field;
    std::function<void(TrajectoryData&)> mutate;
  };
  const std::vector<Case> cases = {
      {"invalid_batch", "observation_width",
       [](TrajectoryData& d) { d.set_observation_width(d.observation_width() + 1); }},
      {"invalid_batch", "num_actions", [](TrajectoryData& d) { d.set_num_actions(3); }},
      {"invalid_batch", "num_agents", [](TrajectoryData& d) { d.set_num_agents(3); }},
      {"invalid_batch", "policy_version", [](TrajectoryData& d) { d.set_policy_version(8); }},
      {"invalid_batch", "observation", [&](TrajectoryData& d) { d.set_observation(5, nan); }},
      {"invalid_batch", "observation", [](TrajectoryData& d) { d.mutable_observation()->RemoveLast(); }},
      {"invalid_batch", "state", [&](TrajectoryData& d) { d.set_state(0, inf); }},
      {"invalid_batch", "reward", [&](TrajectoryData& d) { d.set_reward(2, nan); }},
      {"invalid_batch", "log_prob", [&](TrajectoryData& d) { d.set_log_prob(1, -inf); }},
      {"log_prob_out_of_range", "log_prob", [](TrajectoryData& d) { d.set_log_prob(1, 0.5f); }},
      {"log_prob_out_of_range", "log_prob", [](TrajectoryData& d) { d.set_log_prob(1, -1e30f); }},
      {"invalid_batch", "action", [](TrajectoryData& d) { d.set_action(0, 99); }},
      {"invalid_batch", "action", [](TrajectoryData& d) { d.set_action(0, -1); }},
      {"invalid_batch", "action", [](TrajectoryData& d) { d.clear_action(); }},
      {"invalid_batch", "agent", [](TrajectoryData& d) { d.set_agent(0, 2); }},
      {"invalid_batch", "agent", [](TrajectoryData& d) { d.set_agent(0, 1 - d.agent(0)); }},
      {"invalid_batch", "legal", [](TrajectoryData& d) { d.mutable_legal()->push_back(1); }},
      {"invalid_batch", "legal", [](TrajectoryData& d) { (*d.mutable_legal())[0] = 7; }},
      {"invalid_batch", "last", [](TrajectoryData& d) { (*d.mutable_last())[d.last().size() - 1] = 0; }},
      // A sampling step marked as the end of its trajectory.
      {"invalid_batch", "action", [&](TrajectoryData& d) { (*d.mutable_last())[sample_step] = 1; }},
      // A mask the env would not write: a process the agent may sample marked illegal.
      {"invalid_batch", "legal",
       [&](TrajectoryData& d) {
         const int other = (d.action(sample_step) + 1) % 5;
         (*d.mutable_legal())[static_cast<size_t>(sample_step) * 6 + other] = 0;
       }},
      {"observation_out_of_range", "observation", [](TrajectoryData& d) { d.set_observation(0, 1e30f); }},
      {"observation_out_of_range", "observation",
       [](TrajectoryData& d) { d.set_observation(0, d.observation(0) + 0.1f); }},
      {"observation_out_of_range", "observation",
       [](TrajectoryData& d) { d.set_observation(5, 0.5f); }},  // a message slot
      {"observation_out_of_range", "observation",
       [](TrajectoryData& d) { d.set_observation(5, 1.0f), d.set_observation(6, 1.0f); }},
      {"observation_out_of_range", "state", [](TrajectoryData& d) { d.set_state(0, 0.5f); }},  // agent 0's own block
      {"reward_out_of_range", "reward", [](TrajectoryData& d) { d.set_reward(0, 3e38f); }},
      {"reward_out_of_range", "reward", [](TrajectoryData& d) { d.set_reward(0, -3e38f); }},
      {"reward_out_of_range", "reward", [](TrajectoryData& d) { d.set_reward(0, 1e18f); }},
      {"inconsistent_episode", "reward",
       [&](TrajectoryData& d) { d.set_reward(stop_step, d.reward(stop_step) - 0.3f); }},
      {"forged_episode_sums", "episodes", [](TrajectoryData& d) { d.set_episodes(1); }},
      {"invalid_batch", "episode sums", [](TrajectoryData& d) { d.set_bayes_risk_sum(std::nan("")); }},
      {"forged_episode_sums", "bayes_risk_sum", [](TrajectoryData& d) { d.set_bayes_risk_sum(-1e308); }},
      {"forged_episode_sums", "wrong_sum", [](TrajectoryData& d) { d.set_wrong_sum(-1e308); }},
      {"forged_episode_sums", "samples_sum", [](TrajectoryData& d) { d.set_samples_sum(d.samples_sum() + 1); }},
      {"invalid_batch", "anomaly", [](TrajectoryData& d) { d.set_anomaly(0, 5); }},
      {"invalid_batch", "anomaly", [](TrajectoryData& d) { d.mutable_anomaly()->RemoveLast(); }},
      {"invalid_batch", "anomaly", [](TrajectoryData& d) { d.set_anomaly(1, (d.anomaly(1) + 1) % 5); }},
      // Another anomaly, one that no agent declared, for an episode where an agent was right:
      // its declarations are then wrong in a way the terminal cost does not say.
      {"inconsistent_episode", "anomaly",
       [](TrajectoryData& d) {
         const int obs = d.observation_width();
         auto declared = [&](int t) {
           const float* p = d.observation().data() + t * obs;
           return static_cast<int>(std::max_element(p, p + 5) - p);
         };
         for (int start = 0; start < d.action_size();) {
           std::vector<int> ends;
           for (int t = start; static_cast<int>(ends.size()) < 2; ++t) {
             if (d.last()[t] == 1) ends.push_back(t);
           }
           const int h = d.anomaly(start);
           if (declared(ends[0]) == h || declared(ends[1]) == h) {
             int other = 0;
             while (other == h || other == declared(ends[0]) || other == declared(ends[1])) ++other;
             for (int t = start; t <= ends[1]; ++t) d.set_anomaly(t, other);
             return;
           }
           start = ends[1] + 1;
         }
       }},
      {"not_behaviour_policy", "log_prob",
       [](TrajectoryData& d) {
         for (int t = 0; t < d.log_prob_size(); ++t) d.set_log_prob(t, 0.0f);
       }},
      {"not_behaviour_policy", "log_prob", [](TrajectoryData& d) { d.set_log_prob(3, d.log_prob(3) - 0.05f); }},
  };
  for (const auto& c : cases) {
    const BatchRefusal why = Refusal(c.mutate);
    EXPECT_EQ(why.reason, c.reason) << why.detail;
    EXPECT_EQ(why.detail.rfind(c.field, 0), 0u)
        << "want a refusal naming " << c.field << ", got '" << why.detail << "'";
  }
  // An action the legal mask forbids.
  const BatchRefusal why =
      Refusal([&](TrajectoryData& d) { (*d.mutable_legal())[static_cast<size_t>(d.action(0))] = 0; });
  EXPECT_NE(why.detail.find("was not legal"), std::string::npos) << why.detail;
}

TEST_F(WireTest, RewardBoundsAreTheScenariosToTheLastStep) {
  // M = 5, K = 2, c = 0.01, horizon 300, J = [0, 1, 2], no horizon penalty, no shaping.
  const RewardBounds bounds = StepRewardBounds(spec_, 0.0);
  EXPECT_DOUBLE_EQ(bounds.lowest, -(0.01 * 300 + 2.0 + 0.02));
  EXPECT_DOUBLE_EQ(bounds.highest, 0.0);
  EXPECT_DOUBLE_EQ(StepRewardBounds(spec_, 0.5).highest, 0.5);
  // A sampling step pays c or c K: the other of the two passes the step check (the episode's
  // sum then disagrees), a little beyond either does not.
  const int t = FirstStep(false);
  const float other = data_.reward(t) == -0.02f ? -0.01f : -0.02f;
  EXPECT_EQ(Refusal([&](TrajectoryData& d) { d.set_reward(t, other); }).reason, "inconsistent_episode");
  EXPECT_EQ(Refusal([&](TrajectoryData& d) { d.set_reward(t, -0.0201f); }).reason, "reward_out_of_range");
  EXPECT_EQ(Refusal([&](TrajectoryData& d) { d.set_reward(t, -0.0099f); }).reason, "reward_out_of_range");
  // A stop carries at most c (K - 1) horizon + max J.
  const int s = FirstStep(true);
  EXPECT_EQ(Refusal([&](TrajectoryData& d) { d.set_reward(s, -5.0f); }).reason, "inconsistent_episode");
  EXPECT_EQ(Refusal([&](TrajectoryData& d) { d.set_reward(s, -5.001f); }).reason, "reward_out_of_range");
  EXPECT_EQ(Refusal([&](TrajectoryData& d) { d.set_reward(s, 0.001f); }).reason, "reward_out_of_range");
}

TEST_F(WireTest, LogProbFloorAndGrantSize) {
  context_.behaviour = nullptr;  // the range alone
  EXPECT_EQ(Refusal([](TrajectoryData& d) { d.set_log_prob(2, kMinLogProb); }).reason, "");
  EXPECT_EQ(Refusal([](TrajectoryData& d) { d.set_log_prob(2, std::nextafter(kMinLogProb, -100.0f)); }).reason,
            "log_prob_out_of_range");
  EXPECT_EQ(Refusal([](TrajectoryData& d) { d.set_log_prob(2, 0.0f); }).reason, "");
  context_.max_steps = data_.action_size();
  EXPECT_EQ(Refusal([](TrajectoryData&) {}).reason, "");
  context_.max_steps = data_.action_size() - 1;
  EXPECT_EQ(Refusal([](TrajectoryData&) {}).reason, "oversized");
}

TEST_F(WireTest, OlderPolicyVersionsAreTheModesBusinessNotTheChecks) {
  context_.current_version = 100;
  EXPECT_FALSE(CheckTrajectoryData(data_, spec_, context_).has_value());
}

TEST_F(WireTest, AnotherActorsLogProbsAreRefused) {
  const auto other = RandomActor(spec_, 7, /*seed=*/12);
  context_.behaviour = other.get();
  EXPECT_EQ(Refusal([](TrajectoryData&) {}).reason, "not_behaviour_policy");
}

TEST_F(WireTest, AnAuditOfSomeStepsCatchesForgedOnesAndPassesHonestOnes) {
  TrajectoryData forged = data_;
  for (int t = 0; t < forged.log_prob_size(); ++t) forged.set_log_prob(t, 0.0f);
  TrajectoryData one_forged = data_;
  one_forged.set_log_prob(4, one_forged.log_prob(4) - 0.5f);
  int caught_one = 0;
  for (uint64_t seed = 1; seed <= 50; ++seed) {
    EXPECT_FALSE(CheckBehaviourLogProbs(data_, *actor_, 0.1, seed).has_value()) << "seed " << seed;
    const auto refusal = CheckBehaviourLogProbs(forged, *actor_, 0.1, seed);
    EXPECT_TRUE(refusal && refusal->reason == "not_behaviour_policy") << "seed " << seed;
    caught_one += CheckBehaviourLogProbs(one_forged, *actor_, 0.1, seed).has_value();
  }
  // One forged step of the batch is audited with probability 0.1: caught in 5 of 50 audits on
  // average; at least once and far from always (P(0 of 50) = 0.005, P(> 15) < 1e-4).
  EXPECT_GE(caught_one, 1);
  EXPECT_LE(caught_one, 15);
  EXPECT_TRUE(CheckBehaviourLogProbs(one_forged, *actor_, 1.0, 1).has_value());  // every step: always
}

TEST_F(WireTest, FrameSizeAndSessionAreReadBeforeParsing) {
  WorkerEnvelope envelope;
  envelope.set_session(0xABCDEF0123ull);
  *envelope.mutable_trajectories() = data_;
  const std::string bytes = Serialize(envelope);
  EXPECT_EQ(PeekSession(bytes.data(), bytes.size()), std::optional<uint64_t>(0xABCDEF0123ull));
  EXPECT_LE(static_cast<int64_t>(bytes.size()), MaxTrajectoryFrameBytes(spec_, data_.action_size()));
  WorkerEnvelope hello;
  hello.mutable_hello()->set_worker_name("w");
  const std::string hello_bytes = Serialize(hello);
  EXPECT_EQ(PeekSession(hello_bytes.data(), hello_bytes.size()), std::optional<uint64_t>(0));
  const std::string junk = "\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff";
  EXPECT_FALSE(PeekSession(junk.data(), junk.size()).has_value());
  EXPECT_FALSE(PeekSession(bytes.data(), 3).has_value());  // cut inside the session varint
}

// Honest batches pass every check in every kind of scenario the spec allows, so training on
// any of them (a lossy channel included) is possible through the distributed runtime.
TEST(WireScenarios, HonestBatchesAreAccepted) {
  struct Scenario {
    const char* env;
    double shaping;
  };
  const std::vector<Scenario> scenarios = {
      {"num_processes: 5", 0.5},
      {"num_processes: 6 layout: OVERLAP declaration: NOT_MINE", 0.0},
      {"num_processes: 6 layout: NO_OVERLAP declaration: LEARNED", 0.2},
      {"num_processes: 4 num_agents: 3 peer_sample_counts: true", 0.0},
      {"num_processes: 4 messages: NONE", 0.0},
      {"num_processes: 3 horizon: 4 horizon_penalty: 0.7 terminal_cost: [0, 1, 1]", 1.0},
      {"num_processes: 3 num_agents: 1 sampling_cost: 0.001", 0.0},
      // Lossy, late channels: "nothing received" rounds, counts and evidence of what arrived.
      {"num_processes: 4 num_agents: 3 peer_sample_counts: true channel { loss: 0.3 delay: 2 }", 0.0},
      {"num_processes: 5 peer_evidence: true declaration: LEARNED channel { loss: 0.5 }", 0.2},
      // Symbols chosen after the sample: a symbol step after every sample, shaped as any other.
      {"num_processes: 4 messages: LEARNED_SYMBOLS symbol_bits: 3 own_last_sample: true symbols_after_sample: true "
       "channel { loss: 0.3 delay: 1 }",
       0.3},
  };
  for (const Scenario& scenario : scenarios) {
    const EnvSpec spec = SpecFromText(scenario.env);
    const auto actor = RandomActor(spec, 3);
    RolloutCollector collector(WithObservationModel(spec), 8, 5, 0, scenario.shaping);
    const TrajectoryData data = ToWire(collector.Collect(actor, 2000), 1);
    BatchContext context;
    context.current_version = 3;
    context.reward_shaping = scenario.shaping;
    context.behaviour = actor.get();
    const auto refusal = CheckTrajectoryData(data, spec, context);
    EXPECT_FALSE(refusal.has_value()) << scenario.env << ": " << refusal->reason << ": " << refusal->detail;
  }
}

}  // namespace
}  // namespace marla
