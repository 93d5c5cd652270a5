// aif:P, the action-inference rule: its fitted increments have the meaning they should, it
// reduces to threshold:P when nothing is received, and it beats fusion on the paper's scenario
// (fixed seeds; the paired difference's 95% interval must exclude zero).
#include "common/aif_policy.h"

#include <gtest/gtest.h>

#include "rollout_worker/make_policy.h"
#include "tests/test_util.h"

namespace marla {
namespace {

using marla::testing::SpecFromText;

EvalSummary EvalRun(const EnvSpec& spec, const std::string& policy, int64_t episodes, uint64_t seed) {
  auto p = MakePolicy(policy, spec, seed);
  EvalOptions options;
  options.episodes = episodes;
  options.seed = seed;
  return Evaluate(spec, *p, options);
}

TEST(AifPolicyTest, FittedIncrementsSayStayingIsForAndLeavingAgainst) {
  const EnvSpec spec = SpecFromText("num_processes: 10 terminal_cost: [0, 1, 2]");
  const AifIncrements inc = FitAifIncrements(spec, AifParameters{});
  ASSERT_EQ(static_cast<int>(inc.stay.size()), kAifMaxRun);
  // After one sample of i, a peer that stays is evidence for i, one that leaves against it;
  // leaving after a long run says more than leaving after one sample.
  EXPECT_GT(inc.stay[0], 0.1);
  EXPECT_LT(inc.leave[0], -0.1);
  EXPECT_LT(inc.leave[15], inc.leave[0] - 0.5);
  EXPECT_LT(inc.stay[15], inc.stay[0]);
  // Deterministic: fitted on seeds of its own.
  const AifIncrements again = FitAifIncrements(spec, AifParameters{});
  EXPECT_EQ(again.stay, inc.stay);
  EXPECT_EQ(again.leave, inc.leave);
}

TEST(AifPolicyTest, WithoutMessagesItIsTheThresholdRule) {
  const EnvSpec spec = SpecFromText("num_processes: 6 messages: NONE");
  const EvalSummary aif = EvalRun(spec, "aif:0.95", 5000, 3);
  const EvalSummary threshold = EvalRun(spec, "threshold:0.95", 5000, 3);
  EXPECT_EQ(aif.bayes_risk.mean, threshold.bayes_risk.mean);
  EXPECT_EQ(aif.agents[0].avg_samples.mean, threshold.agents[0].avg_samples.mean);
}

TEST(AifPolicyTest, BeatsTheBestFusionOnThePapersScenario) {
  const EnvSpec spec = SpecFromText("num_processes: 10 sampling_cost: 0.01 terminal_cost: [0, 1, 2]");
  // fusion:0.9 is fusion's best P here (0.8, 0.85, 0.9, 0.95 measured).
  const EvalSummary fusion = EvalRun(spec, "fusion:0.9", 20000, 41);
  const EvalSummary aif = EvalRun(spec, "aif:0.95", 20000, 41);
  const MeanCi paired = PairedDifference(aif, fusion);
  EXPECT_LT(paired.mean + paired.ci95, 0.0) << "aif - fusion = " << paired.mean << " +- " << paired.ci95;
  EXPECT_TRUE(MakePolicy("aif:0.9", spec, 1)->decentralized());
}

TEST(AifPolicyTest, BadSpecsNameThePart) {
  const EnvSpec spec = SpecFromText("num_processes: 4");
  for (const char* bad : {"aif", "aif:", "aif:1", "aif:0.9:0.5", "aif:0.9:3:0.5", "aif:0.9:0.5:x"}) {
    EXPECT_THROW(MakePolicy(bad, spec, 1), PolicySpecError) << bad;
  }
  try {
    MakePolicy("aif:0.9:3:0.5", spec, 1);
    ADD_FAILURE() << "accepted";
  } catch (const PolicySpecError& e) {
    EXPECT_NE(std::string(e.what()).find("LAMBDA"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace marla
