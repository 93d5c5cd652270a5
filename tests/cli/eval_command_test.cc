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

// --messages and --evidence-bits override the config's scheme (a bad name is bad input), and
// --episode-risks writes each episode's team cost per policy, whose mean is the table's risk.
TEST(EvalCommandTest, EpisodeRisksPairSchemesRunOnTheSameSeed) {
  const std::filesystem::path dir = marla::testing::TempDir("eval-risks");
  std::filesystem::create_directories(dir);
  auto run = [&](const std::string& messages, std::optional<int> bits, const std::string& name) {
    EvalCommandOptions o;
    o.config_path = MARLA_SOURCE_DIR "/deploy/configs/independent-m5.textproto";
    o.sweep = "fusion:0.9,0.95";
    o.episodes = 3000;
    o.seed = 8;
    o.messages = messages;
    o.evidence_bits = bits;
    o.json_path = (dir / (name + ".json")).string();
    o.episode_risks_path = (dir / (name + ".csv")).string();
    return RunEvalCommand(o);
  };
  EXPECT_EQ(run("LOUD_SHOUTING", std::nullopt, "bad"), 2);
  EXPECT_EQ(run("LAST_ACTION", 2, "bad"), 2);  // evidence_bits without QUANTIZED_EVIDENCE
  ASSERT_EQ(run("QUANTIZED_EVIDENCE", 2, "quantized"), 0);
  ASSERT_EQ(run("LAST_ACTION", std::nullopt, "last"), 0);
  {  // a quantized config played under another scheme: its evidence_bits are dropped, not refused
    EvalCommandOptions o;
    o.config_path = (dir / "quantized.textproto").string();
    std::ofstream(o.config_path) << "env { num_processes: 5 messages: QUANTIZED_EVIDENCE evidence_bits: 3 }";
    o.policy = "fusion:0.9";
    o.episodes = 100;
    o.messages = "NONE";
    EXPECT_EQ(RunEvalCommand(o), 0);
  }
  auto column = [&](const std::string& name, int c) {
    std::ifstream in(dir / (name + ".csv"));
    std::string line;
    std::getline(in, line);
    EXPECT_EQ(line, "episode,fusion:0.9,fusion:0.95");
    std::vector<double> values;
    while (std::getline(in, line)) {
      size_t at = 0;
      for (int i = 0; i < c; ++i) at = line.find(',', at) + 1;
      values.push_back(std::stod(line.substr(at)));
    }
    return values;
  };
  const std::vector<double> quantized = column("quantized", 2), last = column("last", 2);
  ASSERT_EQ(quantized.size(), 3000u);
  ASSERT_EQ(last.size(), 3000u);
  std::ifstream in(dir / "quantized.json");
  const double table = nlohmann::json::parse(in)["sweep"][1]["bayes_risk"].get<double>();
  double sum = 0.0, diff = 0.0;
  for (size_t n = 0; n < quantized.size(); ++n) sum += quantized[n], diff += quantized[n] - last[n];
  EXPECT_NEAR(sum / 3000, table, 1e-9);
  EXPECT_LT(diff / 3000, 0.0);  // two bits of each peer sample help fusion (M = 5, c = 0.01)
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace marla
