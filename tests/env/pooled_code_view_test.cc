#include "env/pooled_code_view.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "tests/test_util.h"

namespace marla {
namespace {

using testing::SpecFromText;

// Agent 0 samples processes 0-3, agent 1 only 2 and 3: each agent's pick respects its own access.
EnvSpec TwoAgentsOnFourProcesses() {
  return SpecFromText(
      "num_processes: 4 messages: LEARNED_SYMBOLS symbol_bits: 2 symbols_after_sample: true "
      "agent { } agent { processes: [2, 3] }");
}

TEST(PooledCodeViewsTest, StartsAtThePriorAndPicksEachAgentsLowestAccessibleProcess) {
  const EnvSpec spec = TwoAgentsOnFourProcesses();
  PooledCodeViews views(spec, 2);
  EXPECT_EQ(views.levels(), 4);
  views.Start(1);
  for (int i = 0; i < 4; ++i) EXPECT_DOUBLE_EQ(views.view(1)[i], std::log(spec.prior[i])) << i;
  EXPECT_EQ(views.pick(1, 0), 0);
  EXPECT_EQ(views.pick(1, 1), 2);
  std::vector<double> weights(4);
  EXPECT_DOUBLE_EQ(views.Weights(1, weights.data()), 4.0);  // a uniform prior: four weights of 1
}

TEST(PooledCodeViewsTest, AddsEachLevelAtItsSendersPickAndIgnoresWhatIsNoLevel) {
  const EnvSpec spec = TwoAgentsOnFourProcesses();
  EnvSpec levels = spec;
  SetEvidenceLevels(levels, 4);
  const std::vector<double>& llr = levels.evidence_bin_llr;
  PooledCodeViews views(spec, 1);
  views.Start(0);
  views.Add(0, 0, 3);   // at process 0, agent 0's pick
  views.Add(0, 1, 0);   // at process 2, agent 1's pick
  views.Add(0, 1, -1);  // nothing heard
  views.Add(0, 1, 4);   // past the levels
  views.Pick(0);
  const double base = std::log(0.25);
  EXPECT_DOUBLE_EQ(views.view(0)[0], base + llr[3]);
  EXPECT_DOUBLE_EQ(views.view(0)[1], base);
  EXPECT_DOUBLE_EQ(views.view(0)[2], base + llr[0]);
  EXPECT_DOUBLE_EQ(views.view(0)[3], base);
  ASSERT_GT(llr[3], 0.0);  // the top level is for the anomaly, the bottom against it
  ASSERT_LT(llr[0], 0.0);
  EXPECT_EQ(views.pick(0, 0), 0);  // the level for the anomaly keeps agent 0 where it was
  EXPECT_EQ(views.pick(0, 1), 3);  // agent 1 leaves process 2 for its other one
  // A sample's level: the bin of equal mass it falls in, the same as the code's.
  for (double x : {-2.0, 0.3, 0.5, 0.7, 3.0}) EXPECT_EQ(views.Level(x), levels.EvidenceBin(x)) << x;
}

TEST(PooledCodeViewsTest, TwoSlotsFedTheSameRoundsStayEqualToTheLastBit) {
  const EnvSpec spec = TwoAgentsOnFourProcesses();
  PooledCodeViews views(spec, 2);
  views.Start(0);
  views.Start(1);
  for (int round = 0; round < 40; ++round) {
    for (int s = 0; s < 2; ++s) {
      for (int j = 0; j < 2; ++j) views.Add(s, j, (round * 7 + j * 3) % 4);
      views.Pick(s);
    }
    for (int i = 0; i < 4; ++i) ASSERT_EQ(views.view(0)[i], views.view(1)[i]) << "round " << round;
    for (int j = 0; j < 2; ++j) ASSERT_EQ(views.pick(0, j), views.pick(1, j)) << "round " << round;
  }
}

}  // namespace
}  // namespace marla
