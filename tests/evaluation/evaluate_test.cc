#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "comparison/eval_report.h"
#include "comparison/make_policy.h"
#include "tests/eval_util.h"
#include "tests/test_util.h"

namespace marla {
namespace {

using marla::testing::SpecFromText;

// 3,000 episodes of `seed` with `envs` environments stepped together.
EvalSummary EvalRun(const EnvSpec& spec, const std::string& policy, int envs, uint64_t seed) {
  return marla::testing::EvalPolicy(spec, policy, 3000, seed, envs);
}

void ExpectSame(const EvalSummary& a, const EvalSummary& b) {
  EXPECT_EQ(a.bayes_risk.mean, b.bayes_risk.mean);
  EXPECT_EQ(a.bayes_risk.ci95, b.bayes_risk.ci95);
  for (size_t k = 0; k < a.agents.size(); ++k) {
    EXPECT_EQ(a.agents[k].error_rate.mean, b.agents[k].error_rate.mean);
    EXPECT_EQ(a.agents[k].avg_samples.mean, b.agents[k].avg_samples.mean);
  }
}

TEST(EvaluateTest, SameSeedSameNumbersWhateverTheBatchSize) {
  const EnvSpec spec = SpecFromText("num_processes: 7");
  for (const char* policy : {"threshold:0.95", "random:0.9", "fusion:0.95", "pooled:0.95"}) {
    SCOPED_TRACE(policy);
    const EvalSummary base = EvalRun(spec, policy, 1, 21);
    ExpectSame(base, EvalRun(spec, policy, 1, 21));
    ExpectSame(base, EvalRun(spec, policy, 13, 21));
    ExpectSame(base, EvalRun(spec, policy, 512, 21));
    EXPECT_NE(base.bayes_risk.mean, EvalRun(spec, policy, 64, 22).bayes_risk.mean);
  }
}

TEST(EvaluateTest, JsonHasTheDocumentedFields) {
  const EnvSpec spec = SpecFromText("num_processes: 5 layout: OVERLAP declaration: NOT_MINE");
  const EvalSummary s = EvalRun(spec, "threshold:0.9", 64, 1);
  const nlohmann::json j = EvalSummaryToJson(s);
  EXPECT_EQ(j["episodes"], 3000);
  EXPECT_DOUBLE_EQ(j["bayes_risk"].get<double>(), s.bayes_risk.mean);
  EXPECT_GT(j["bayes_risk_ci95"].get<double>(), 0);
  ASSERT_EQ(j["agents"].size(), 2u);
  for (const char* key : {"error_rate", "error_rate_ci95", "avg_samples", "avg_samples_ci95"}) {
    EXPECT_TRUE(j["agents"][1].contains(key)) << key;
  }
  const std::string table = FormatEvalTable(spec, {s});
  EXPECT_NE(table.find("none named"), std::string::npos) << "restricted layouts report missed anomalies";
}

TEST(EvaluateTest, PairedDifferencesUseTheSharedEpisodes) {
  const EnvSpec spec = SpecFromText("num_processes: 5");
  const EvalSummary a = EvalRun(spec, "threshold:0.9", 64, 3), b = EvalRun(spec, "threshold:0.95", 64, 3);
  const MeanCi d = PairedDifference(a, b);
  EXPECT_NEAR(d.mean, a.bayes_risk.mean - b.bayes_risk.mean, 1e-9);
  // Common random numbers: the paired interval is tighter than the two intervals combined.
  EXPECT_LT(d.ci95, std::hypot(a.bayes_risk.ci95, b.bayes_risk.ci95));
  EXPECT_GT(d.ci95, 0);
  const MeanCi self = PairedDifference(a, a);
  EXPECT_EQ(self.mean, 0);
  EXPECT_EQ(self.ci95, 0);
  // Different episodes (another count) cannot be paired.
  EvalOptions fewer;
  fewer.episodes = 100;
  auto p = MakePolicy("threshold:0.9", spec, 3);
  EXPECT_THROW(PairedDifference(a, Evaluate(spec, *p, fewer)), std::invalid_argument);
  // The table shows it for every row but the best.
  const std::string table = FormatEvalTable(spec, {a, b}, BestByBayesRisk({a, b}));
  EXPECT_NE(table.find("minus best (paired)"), std::string::npos);
  char shown[32];
  std::snprintf(shown, sizeof shown, "%+.4f ± ", std::abs(d.mean));
  EXPECT_NE(table.find(shown), std::string::npos) << table;
  // Against a named reference (`marla eval --paired-with`), whichever is better: a minus b.
  const std::string against_b = FormatEvalTable(spec, {a, b}, BestByBayesRisk({a, b}), /*reference=*/1);
  EXPECT_NE(against_b.find("minus threshold:0.95 (paired)"), std::string::npos) << against_b;
  std::snprintf(shown, sizeof shown, "%+.4f ± ", d.mean);
  EXPECT_NE(against_b.find(shown), std::string::npos) << against_b;
}

// A row of an evaluation table with only what the Best* pickers read.
EvalSummary Row(const std::string& policy, double risk, bool centralized = false) {
  EvalSummary s;
  s.policy = policy;
  s.bayes_risk.mean = risk;
  s.centralized = centralized;
  return s;
}

TEST(EvaluateTest, BestOfKindLooksOnlyAtThatRulesRowsFromFirstOn) {
  const std::vector<EvalSummary> rows = {Row("fusion:0.7", 0.1),    Row("checkpoint:a", 0.2), Row("fusion:0.8", 0.5),
                                         Row("fusion:0.9", 0.4),    Row("aif:0.95", 0.3),     Row("fusionx:0.9", 0.0),
                                         Row("threshold:0.9", 0.05)};
  EXPECT_EQ(BestOfKind(rows, "fusion"), 0);
  EXPECT_EQ(BestOfKind(rows, "fusion", 1), 3);  // rows before `first` (the trained ones) are skipped
  EXPECT_EQ(BestOfKind(rows, "aif"), 4);
  EXPECT_EQ(BestOfKind(rows, "pooled"), -1);
}

TEST(EvaluateTest, BestDecentralizedSkipsTheCentralizedBoundAndTheRowsBeforeFirst) {
  const std::vector<EvalSummary> rows = {Row("checkpoint:a", 0.1, false), Row("fusion:0.9", 0.5, false),
                                         Row("aif:0.95", 0.4, false), Row("pooled:0.95", 0.2, true)};
  EXPECT_EQ(BestDecentralized(rows), 0);
  EXPECT_EQ(BestDecentralized(rows, 1), 2);  // pooled is lower but is not a decentralized rule
  EXPECT_EQ(BestDecentralized({Row("pooled:0.95", 0.2, true)}), -1);
  EXPECT_EQ(BestByBayesRisk(rows), 0);
}

TEST(EvaluateTest, ConfidenceIntervalFormulas) {
  // A proportion: Wilson's half-width is positive even with no successes.
  EXPECT_GT(ProportionWithCi(0, 1000).ci95, 0.0);
  EXPECT_NEAR(ProportionWithCi(500, 1000).ci95, 1.96 * std::sqrt(0.25 / 1000), 1e-3);
  EXPECT_NEAR(MeanWithCi({1, 2, 3, 4}).mean, 2.5, 1e-12);
  EXPECT_NEAR(MeanWithCi({1, 2, 3, 4}).ci95, 1.959964 * std::sqrt(1.6666666667 / 4), 1e-6);
}

}  // namespace
}  // namespace marla
