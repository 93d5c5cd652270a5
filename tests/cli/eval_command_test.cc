#include "cli/eval_command.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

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

TEST(EvalCommandTest, ASweepExpandsAndItsBestHasTheLowestRisk) {
  const EnvSpec spec = SpecFromText("num_processes: 5");
  std::vector<EvalSummary> rows;
  for (const auto& p : ExpandSweep("threshold:0.6,0.9,0.999")) rows.push_back(EvalRun(spec, p, 64, 3));
  const int best = BestByBayesRisk(rows);
  for (const auto& r : rows) EXPECT_LE(rows[best].bayes_risk.mean, r.bayes_risk.mean);
  EXPECT_EQ(ExpandSweep("threshold:0.9,0.99,fusion:0.9,0.95"),
            (std::vector<std::string>{"threshold:0.9", "threshold:0.99", "fusion:0.9", "fusion:0.95"}));
}

// --channel-loss overrides env.channel.loss: out of [0, 1) is refused as bad input (exit 2);
// a lossy channel costs fusion, which reads its peer's declaration, on the same episodes.
TEST(EvalCommandTest, ChannelLossOverridesTheConfigsChannel) {
  const std::filesystem::path json = marla::testing::TempDir("eval-loss");
  std::filesystem::create_directories(json);
  auto risk = [&](std::optional<double> loss) {
    EvalCommandOptions o;
    o.config_path = MARLA_SOURCE_DIR "/deploy/configs/independent-m5.textproto";
    o.policy = "fusion:0.9";
    o.episodes = 4000;
    o.seed = 5;
    o.channel_loss = loss;
    o.json_path = (json / "out.json").string();
    EXPECT_EQ(RunEvalCommand(o), 0);
    std::ifstream in(o.json_path);
    return nlohmann::json::parse(in)["bayes_risk"].get<double>();
  };
  EvalCommandOptions bad;
  bad.config_path = MARLA_SOURCE_DIR "/deploy/configs/independent-m5.textproto";
  bad.channel_loss = 1.0;
  EXPECT_EQ(RunEvalCommand(bad), 2);
  EXPECT_GT(risk(0.9), risk(std::nullopt) + 0.01);
  std::filesystem::remove_all(json);
}

}  // namespace
}  // namespace marla
