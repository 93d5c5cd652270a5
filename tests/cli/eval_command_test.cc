#include "cli/eval_command.h"

#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "rollout_worker/eval_report.h"
#include "rollout_worker/make_policy.h"
#include "tests/test_util.h"

namespace marla {
namespace {

using marla::testing::SpecFromText;

EvalSummary EvalRun(const EnvSpec& spec, const std::string& policy, int envs, uint64_t seed) {
  auto p = MakePolicy(policy, spec, seed);
  EvalOptions options;
  options.episodes = 3000;
  options.seed = seed;
  options.num_envs = envs;
  return Evaluate(spec, *p, options);
}

TEST(EvalCommandTest, ASweepExpandsAndItsBestHasTheLowestRisk) {
  const EnvSpec spec = SpecFromText("num_processes: 5");
  std::vector<EvalSummary> rows;
  for (const auto& p : ExpandSweep("threshold:0.6,0.9,0.999")) rows.push_back(EvalRun(spec, p, 64, 3));
  const int best = BestByBayesRisk(rows);
  for (const auto& r : rows) EXPECT_LE(rows[best].bayes_risk.mean, r.bayes_risk.mean);
  EXPECT_EQ(ExpandSweep("threshold:0.9,0.99,fusion:0.9,0.95"),
            (std::vector<std::string>{"threshold:0.9", "threshold:0.99", "fusion:0.9", "fusion:0.95"}));
}

}  // namespace
}  // namespace marla
