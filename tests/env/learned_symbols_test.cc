// messages: LEARNED_SYMBOLS: an action is a (symbol, base action) pair, the symbol is what the
// agent sends, and its peers observe it.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "env/config.h"
#include "env/env_spec.h"
#include "env/vec_env.h"
#include "tests/test_util.h"

namespace marla {
namespace {

using testing::SpecFromText;

TEST(LearnedSymbolsTest, AnActionIsASymbolAndABaseAction) {
  const EnvSpec spec = SpecFromText("num_processes: 4 messages: LEARNED_SYMBOLS symbol_bits: 2 horizon: 50");
  const int a = spec.base_actions();
  ASSERT_EQ(a, 5);  // sample 0..3, stop
  EXPECT_EQ(spec.num_actions(), 4 * a);
  EXPECT_EQ(spec.message_bits(), 2);
  EXPECT_EQ(spec.symbol_bound(), 4);
  EXPECT_EQ(spec.observation_size(), 4 + 4);  // posterior, then the peer's symbol one-hot
  EXPECT_EQ(spec.BaseAction(3 * a + 2), 2);
  EXPECT_EQ(spec.ActionSymbol(3 * a + 2), 3);
  EXPECT_EQ(spec.SymbolProcess(1), -1);  // a learned symbol names no process
  EXPECT_EQ(spec.SymbolDeclarationIndex(1), -1);

  VecEnv env(spec, 1, 5);
  std::vector<uint8_t> legal(spec.num_actions());
  env.WriteLegalActions(0, legal.data());
  for (int action = 0; action < spec.num_actions(); ++action) EXPECT_EQ(legal[action], 1) << action;
  std::vector<float> obs(spec.observation_size());
  // Agent 0 samples process 2 sending symbol 3; agent 1 samples process 0 sending symbol 1.
  env.Step(std::vector<int32_t>{3 * a + 2, 1 * a + 0});
  EXPECT_EQ(env.last_sampled(0), 2);
  EXPECT_EQ(env.last_sampled(1), 0);
  EXPECT_EQ(env.message_symbol(0), 3);
  EXPECT_EQ(env.received_symbol(1, 0), 3);
  EXPECT_EQ(env.received_symbol(0, 1), 1);
  env.WriteObservation(1, obs.data());
  EXPECT_EQ(std::vector<float>(obs.begin() + 4, obs.end()), (std::vector<float>{0, 0, 0, 1}));
  // Agent 0 stops with symbol 2 and is then silent but for resending it; agent 1 goes on.
  env.Step(std::vector<int32_t>{2 * a + spec.stop_action(), 0 * a + 1});
  EXPECT_FALSE(env.active(0));
  for (int round = 0; round < 3; ++round) {
    EXPECT_EQ(env.received_symbol(1, 0), 2) << round;
    env.WriteObservation(1, obs.data());
    EXPECT_EQ(std::vector<float>(obs.begin() + 4, obs.end()), (std::vector<float>{0, 0, 1, 0}));
    env.Step(std::vector<int32_t>{0, 0 * a + 1});
  }
  EXPECT_THROW(env.Step(std::vector<int32_t>{0, 4 * a}), std::invalid_argument);  // no symbol 4
}

TEST(LearnedSymbolsTest, ConfigRefusesWhatTheSchemeCannotMean) {
  const auto refused = [](const std::string& env_body) {
    try {
      SpecFromText(env_body);
    } catch (const ConfigError& e) {
      return std::string(e.what()).find("symbol_bits") != std::string::npos;
    }
    return false;
  };
  EXPECT_TRUE(refused("messages: LAST_ACTION symbol_bits: 1"));
  EXPECT_TRUE(refused("messages: LEARNED_SYMBOLS symbol_bits: 0"));
  EXPECT_TRUE(refused("messages: LEARNED_SYMBOLS symbol_bits: 9"));
  EXPECT_EQ(SpecFromText("messages: LEARNED_SYMBOLS symbol_bits: 8").num_actions(), 256 * 11);
}

}  // namespace
}  // namespace marla
