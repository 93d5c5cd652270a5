// aif:P, the action-inference rule: its fitted increments have the meaning they should, it
// reduces to threshold:P when nothing is received, and it beats fusion on the paper's scenario
// (fixed seeds; the paired difference's 95% interval must exclude zero); aif-echo:P's echo bins
// mean what they should and it beats aif there.
#include "policies/aif_policy.h"

#include <gtest/gtest.h>

#include <vector>

#include "comparison/make_policy.h"
#include "tests/eval_util.h"
#include "tests/test_util.h"

namespace marla {
namespace {

using marla::testing::SpecFromText;

using marla::testing::EvalPolicy;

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
  const EvalSummary aif = EvalPolicy(spec, "aif:0.95", 5000, 3);
  const EvalSummary threshold = EvalPolicy(spec, "threshold:0.95", 5000, 3);
  EXPECT_EQ(aif.bayes_risk.mean, threshold.bayes_risk.mean);
  EXPECT_EQ(aif.agents[0].avg_samples.mean, threshold.agents[0].avg_samples.mean);
}

TEST(AifPolicyTest, BeatsTheBestFusionOnThePapersScenario) {
  const EnvSpec spec = SpecFromText("num_processes: 10 sampling_cost: 0.01 terminal_cost: [0, 1, 2]");
  // fusion:0.9 is fusion's best P here (0.8, 0.85, 0.9, 0.95 measured).
  const EvalSummary fusion = EvalPolicy(spec, "fusion:0.9", 20000, 41);
  const EvalSummary aif = EvalPolicy(spec, "aif:0.95", 20000, 41);
  const MeanCi paired = PairedDifference(aif, fusion);
  EXPECT_LT(paired.mean + paired.ci95, 0.0) << "aif - fusion = " << paired.mean << " +- " << paired.ci95;
  EXPECT_TRUE(MakePolicy("aif:0.9", spec, 1)->decentralized());
}

TEST(AifPolicyTest, PerfectChannelChangesNothing) {
  // Measured before the channel existed, to the last bit: with nothing lost and nothing late,
  // the rule (its fitted increments included) plays exactly as it did.
  for (const char* channel : {"", "channel { loss: 0 delay: 0 }"}) {
    SCOPED_TRACE(channel);
    const EnvSpec spec = SpecFromText(std::string("num_processes: 10 terminal_cost: [0, 1, 2] ") + channel);
    const EvalSummary aif = EvalPolicy(spec, "aif:0.95", 4000, 23);
    std::printf("aif:0.95 risk %.17g samples %.17g error %.17g\n", aif.bayes_risk.mean, aif.agents[0].avg_samples.mean,
                aif.agents[1].error_rate.mean);
    EXPECT_EQ(aif.bayes_risk.mean, 0.76047499999999768);
    EXPECT_EQ(aif.agents[0].avg_samples.mean, 32.924750000000003);
    EXPECT_EQ(aif.agents[1].error_rate.mean, 0.050500000000000003);
  }
}

// Lost sampling messages hide stay/leave events, so aif's risk rises with the loss (paired on
// the same episodes); fitted on the lossy channel, what still arrives keeps it ahead of hearing
// nothing.
TEST(AifPolicyTest, DegradesWithChannelLossButBeatsNoMessages) {
  std::vector<EvalSummary> runs;
  for (const char* env : {"", "channel { loss: 0.5 }", "messages: NONE"}) {
    runs.push_back(EvalPolicy(SpecFromText(std::string("num_processes: 10 terminal_cost: [0, 1, 2] ") + env),
                              "aif:0.95", 20000, 43));
  }
  for (size_t i = 1; i < runs.size(); ++i) {
    SCOPED_TRACE(i);
    const MeanCi worse = PairedDifference(runs[i], runs[i - 1]);
    std::printf("aif:0.95 risk %.4f +- %.4f; minus the previous %+.4f +- %.4f\n", runs[i].bayes_risk.mean,
                runs[i].bayes_risk.ci95, worse.mean, worse.ci95);
    EXPECT_GT(worse.mean - worse.ci95, 0.0);
  }
}

// Agent 1 (scripted) samples `script(t)` at step t over a channel losing half the messages;
// agent 0 runs aif with a huge "stay" increment and none for "leave", on samples too weak to
// stop it by itself. Returns the step at which agent 0 stopped (-1: still sampling after 60
// steps) and, in *received, whether agent 0 received agent 1's message after each step.
int AifStopStep(int (*script)(int), std::vector<bool>* received) {
  const EnvSpec spec = SpecFromText("num_processes: 4 num_agents: 2 anomaly_mean: 0.01 channel { loss: 0.5 }");
  AifIncrements increments;
  increments.stay.assign(kAifMaxRun, 50.0);
  increments.leave.assign(kAifMaxRun, 0.0);
  auto policy = MakeAifPolicy("aif-test", spec, AifParameters{0.95, 1.0, 0.6}, increments);
  VecEnv env(SpecObservedBy(spec, *policy), 1, 17, 1);
  std::vector<int32_t> actions(2), declarations(2);
  received->clear();
  for (int t = 0; t < 60; ++t) {
    policy->Act(env, actions, declarations);
    if (actions[0] >= spec.num_processes) return t;
    actions[1] = script(t);
    declarations[1] = kRuleDeclaration;
    env.Step(actions, declarations);
    received->push_back(env.received_symbol(0, 1) != kNoMessage);
  }
  return -1;
}

// The step at which agent 0 should stop: one after the first received sample equal to the last
// received one (it reads that stay when acting after it arrived).
int FirstBridgedStay(int (*script)(int), const std::vector<bool>& received) {
  int last = -1;
  for (int t = 0; t < static_cast<int>(received.size()); ++t) {
    if (!received[t]) continue;
    if (last >= 0 && script(last) == script(t)) return t + 1;
    last = t;
  }
  return -1;
}

// Events are read between the samples that arrive: a peer alternating 0, 1, 0, 1 stays in no
// round, but 0, lost, 0 is what agent 0 sees, and it reads that as the stay its increments
// price; a peer that does stay is read at its second sample that arrives.
TEST(AifPolicyTest, ReadsEventsBetweenTheSamplesThatArrive) {
  for (int (*script)(int) : {+[](int t) { return t % 2; }, +[](int) { return 0; }}) {
    std::vector<bool> received;
    const int stopped = AifStopStep(script, &received);
    if (stopped >= 0) received.resize(stopped);  // what had arrived when it decided
    const int want = FirstBridgedStay(script, received);
    ASSERT_GT(want, 0) << "no such stay in 60 steps: pick another seed";
    EXPECT_EQ(stopped, want);
  }
}

// aif-echo's bins mean what they should: after one sample of i, a peer that stays on i says
// less about its own samples when it had read much of i from this agent (the top bin, >= 2
// nats) than when it had read nothing of it (the middle bin); and where no peer can sample what
// this agent samples (disjoint access sets) there is no echo and the rule is aif.
TEST(AifEchoTest, AStayOnWhatIToldThePeerSaysLess) {
  const EnvSpec spec = SpecFromText("num_processes: 10 terminal_cost: [0, 1, 2]");
  AifParameters parameters;
  parameters.echo = true;
  parameters.lambda = DefaultAifLambda(spec, /*echo=*/true);
  const AifIncrements inc = FitAifIncrements(spec, parameters);
  ASSERT_EQ(static_cast<int>(inc.echo_stay.size()), kAifEchoTable);
  const double told = inc.echo_stay[(kAifEchoBins - 1) * kAifMaxRun], untold = inc.echo_stay[2 * kAifMaxRun];
  std::printf("stay after one sample: %.4f where the peer read >= 2 nats from me, %.4f where it read none\n", told,
              untold);
  EXPECT_GT(untold, 0.1);
  EXPECT_LT(told, untold - 0.025);
  const AifIncrements again = FitAifIncrements(spec, parameters);
  EXPECT_EQ(again.echo_stay, inc.echo_stay);
  EXPECT_EQ(again.echo_leave, inc.echo_leave);

  const EnvSpec disjoint = SpecFromText(
      "num_processes: 6 declaration: NOT_MINE agent { processes: [0, 1, 2] } agent { processes: [3, 4, 5] }");
  const EvalSummary aif = EvalPolicy(disjoint, "aif:0.9", 5000, 3);
  const EvalSummary echo = EvalPolicy(disjoint, "aif-echo:0.9", 5000, 3);
  EXPECT_EQ(echo.bayes_risk.mean, aif.bayes_risk.mean);
}

// On the paper's scenario aif-echo beats aif, each at its best P of {0.9, 0.93, 0.95, 0.97}
// (measured: 0.93 and 0.95), on 100,000 episodes; the paired 95% interval must exclude zero.
TEST(AifEchoTest, BeatsAifOnThePapersScenario) {
  const EnvSpec spec = SpecFromText("num_processes: 10 sampling_cost: 0.01 terminal_cost: [0, 1, 2]");
  const EvalSummary aif = EvalPolicy(spec, "aif:0.95", 100000, 41);
  const EvalSummary echo = EvalPolicy(spec, "aif-echo:0.93", 100000, 41);
  const MeanCi paired = PairedDifference(echo, aif);
  std::printf("aif-echo:0.93 %.4f, aif:0.95 %.4f, difference %+.4f +- %.4f\n", echo.bayes_risk.mean,
              aif.bayes_risk.mean, paired.mean, paired.ci95);
  EXPECT_LT(paired.mean + paired.ci95, 0.0);
  EXPECT_TRUE(MakePolicy("aif-echo:0.9", spec, 1)->decentralized());
}

TEST(AifPolicyTest, BadSpecsNameThePart) {
  const EnvSpec spec = SpecFromText("num_processes: 4");
  for (const char* bad : {"aif", "aif:", "aif:1", "aif:0.9:0.5", "aif:0.9:3:0.5", "aif:0.9:0.5:x", "aif-echo",
                          "aif-echo:1.5", "aif-echo:0.9:0.5:0.5:0.5"}) {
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
