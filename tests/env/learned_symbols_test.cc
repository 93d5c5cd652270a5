// messages: LEARNED_SYMBOLS: an action is a (symbol, base action) pair, the symbol is what the
// agent sends, and its peers observe it.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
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

// With peer_sample_counts each peer's one-hot is followed by a count of every symbol received
// from it this episode: a stopped peer's resent symbol counts each round, a count stops at the
// horizon, and the next episode starts from zero.
TEST(LearnedSymbolsTest, SymbolCountsAreTheRunningTallyOfEachSymbolReceived) {
  const EnvSpec spec =
      SpecFromText("num_processes: 4 messages: LEARNED_SYMBOLS symbol_bits: 2 horizon: 4 peer_sample_counts: true");
  const int a = spec.base_actions(), o = spec.observation_size();
  ASSERT_EQ(spec.observation_width_per_peer(), 4 + 4);
  ASSERT_EQ(o, 4 + 8);
  VecEnv env(spec, 1, 5);
  std::vector<float> obs(2 * o);
  const auto feature = [](int n) { return static_cast<float>(n / 10.0); };  // linear: evidence adds up
  const auto counts = [&](int agent) {
    return std::vector<float>(obs.begin() + agent * o + 8, obs.begin() + agent * o + 12);
  };
  env.WriteObservations(obs);
  EXPECT_EQ(counts(0), std::vector<float>(4, 0.0f));
  // Agent 0 sends 3, 3, then stops with 1; agent 1 sends 0, 2, 2.
  env.Step(std::vector<int32_t>{3 * a + 0, 0 * a + 1});
  env.Step(std::vector<int32_t>{3 * a + 1, 2 * a + 1});
  env.WriteObservations(obs);
  EXPECT_EQ(counts(1), (std::vector<float>{0, 0, 0, feature(2)}));
  EXPECT_EQ(counts(0), (std::vector<float>{feature(1), 0, feature(1), 0}));
  EXPECT_EQ(obs[o + 4 + 3], 1.0f);  // the one-hot of this round's symbol is still there
  env.Step(std::vector<int32_t>{1 * a + spec.stop_action(), 2 * a + 1});
  ASSERT_FALSE(env.active(0));
  env.WriteObservations(obs);
  EXPECT_EQ(counts(1), (std::vector<float>{0, feature(1), 0, feature(2)}));
  EXPECT_EQ(counts(0), (std::vector<float>{feature(1), 0, feature(2), 0}));
  env.Step(std::vector<int32_t>{0, 0 * a + 1});  // agent 0 resends its 1
  ASSERT_EQ(env.finished_count(), 0);
  env.WriteObservations(obs);
  EXPECT_EQ(counts(1), (std::vector<float>{0, feature(2), 0, feature(2)}));
  while (env.finished_count() == 0) env.Step(std::vector<int32_t>{0, 0 * a + spec.stop_action()});
  env.WriteObservations(obs);
  EXPECT_EQ(counts(0), std::vector<float>(4, 0.0f));
  EXPECT_EQ(counts(1), std::vector<float>(4, 0.0f));
  // A deployed agent can be handed more rounds than an episode has: the count stops at the horizon.
  VecEnv agent(spec, 1, 5);
  agent.BeginAgentEpisode(1, 0);
  for (int round = 0; round < 9; ++round) agent.ReceiveFromPeers(std::vector<int32_t>{2, kNoMessage});
  agent.WriteObservation(1, obs.data());
  EXPECT_EQ(std::vector<float>(obs.begin() + 8, obs.begin() + 12), (std::vector<float>{0, 0, feature(4), 0}));
}

// own_last_sample: the observation's last 2M values are the one-hot of the process the agent
// sampled last and, there, its sample's log-likelihood ratio; zeros before the first sample.
TEST(LearnedSymbolsTest, OwnLastSampleIsTheProcessSampledLastAndItsRatio) {
  const EnvSpec spec = SpecFromText(
      "num_processes: 4 anomaly_mean: 2 noise_std: 1.5 messages: LEARNED_SYMBOLS symbol_bits: 2 own_last_sample: true");
  const int a = spec.base_actions(), o = spec.observation_size();
  ASSERT_EQ(o, 4 + 4 + 8);
  VecEnv env(spec, 1, 5);
  std::vector<float> obs(2 * o);
  env.WriteObservations(obs);
  EXPECT_EQ(std::vector<float>(obs.begin() + 8, obs.begin() + 16), std::vector<float>(8, 0.0f));
  for (const int process : {2, 0, 3}) {
    env.Step(std::vector<int32_t>{1 * a + process, 1});
    env.WriteObservations(obs);
    std::vector<float> expected(8, 0.0f);
    expected[process] = 1.0f;
    const double ratio = 2.0 * (env.last_observation(0) - 1.0) / (1.5 * 1.5);
    expected[4 + process] = static_cast<float>(std::clamp(ratio, -5.0, 5.0));
    EXPECT_EQ(std::vector<float>(obs.begin() + 8, obs.begin() + 16), expected) << process;
    EXPECT_EQ(obs[o + 8 + 1], 1.0f);  // agent 1 sampled process 1
  }
}

// symbols_after_sample: a round is two Steps. The first plays the actions (a sample's symbol is
// ignored); in the second, only the agents that sampled act, their legal actions are the symbols
// with base action 0, and their observation holds the sample just taken. The symbols reach the
// peers in the same round; the samples are those of the one-phase env, by the same streams.
TEST(LearnedSymbolsTest, SymbolsAfterSampleAreChosenInASecondPhaseAndSentThatRound) {
  const std::string body = "num_processes: 4 messages: LEARNED_SYMBOLS symbol_bits: 2 own_last_sample: true";
  const EnvSpec spec = SpecFromText(body + " symbols_after_sample: true");
  const EnvSpec one_phase = SpecFromText(body);
  const int a = spec.base_actions(), o = spec.observation_size();
  VecEnv env(spec, 1, 5), reference(one_phase, 1, 5);
  EXPECT_FALSE(env.symbol_phase());
  std::vector<uint8_t> legal(spec.num_actions());
  std::vector<float> obs(o);
  env.Step(std::vector<int32_t>{3 * a + 2, 0 * a + 1});
  reference.Step(std::vector<int32_t>{3 * a + 2, 0 * a + 1});
  ASSERT_TRUE(env.symbol_phase());
  EXPECT_EQ(env.received_symbol(1, 0), kNoMessage);  // nothing is sent before the symbols
  EXPECT_EQ(env.last_observation(0), reference.last_observation(0));
  EXPECT_EQ(env.reward(0), -2 * spec.sampling_cost);
  EXPECT_TRUE(env.active(0) && env.active(1));
  env.WriteLegalActions(0, legal.data());
  for (int action = 0; action < spec.num_actions(); ++action) EXPECT_EQ(legal[action], action % a == 0) << action;
  env.WriteObservation(0, obs.data());
  EXPECT_EQ(obs[o - 8 + 2], 1.0f);  // its own last sample is this round's, of process 2
  EXPECT_THROW(env.Step(std::vector<int32_t>{1 * a + 2, 0}), std::invalid_argument);  // base action 2
  env.Step(std::vector<int32_t>{1 * a, 2 * a});
  EXPECT_FALSE(env.symbol_phase());
  EXPECT_EQ(env.reward(0), 0.0);
  EXPECT_EQ(env.received_symbol(1, 0), 1);
  EXPECT_EQ(env.received_symbol(0, 1), 2);
  // Agent 0 stops with symbol 3, sent this round; only agent 1 chooses a symbol.
  env.Step(std::vector<int32_t>{3 * a + spec.stop_action(), 0 * a + 1});
  ASSERT_TRUE(env.symbol_phase());
  EXPECT_FALSE(env.active(0));
  EXPECT_TRUE(env.active(1));
  env.Step(std::vector<int32_t>{0, 1 * a});
  EXPECT_EQ(env.received_symbol(1, 0), 3);
  EXPECT_EQ(env.received_symbol(0, 1), 1);
  // When the last agent stops the episode ends in the first phase: no symbol phase follows.
  env.Step(std::vector<int32_t>{0, spec.stop_action()});
  EXPECT_FALSE(env.symbol_phase());
  ASSERT_EQ(env.finished_count(), 1);
  EXPECT_EQ(env.finished(0).total_samples, 3);
  EXPECT_EQ(env.episode_index(0), 1);

  try {
    SpecFromText("messages: LAST_ACTION symbols_after_sample: true");
    ADD_FAILURE() << "symbols_after_sample without LEARNED_SYMBOLS was accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("symbols_after_sample"), std::string::npos) << e.what();
  }
}

// env.pooled_code_view: each agent adds every symbol of the round, its own too, at the process
// its sender samples by the view (lowest id first among ties), whatever the sender really
// sampled, so the two views stay one. The observation's slot plus the agent's own log posterior is the view against
// its top, every process but the agent's own pick one nat lower.
TEST(LearnedSymbolsTest, PooledCodeViewAddsEachLevelAtTheProcessItsSenderSamplesByTheView) {
  const std::string body = "num_processes: 4 messages: LEARNED_SYMBOLS symbol_bits: 2 symbols_after_sample: true";
  const EnvSpec spec = SpecFromText(body + " pooled_code_view: true");
  ASSERT_TRUE(spec.observes_peer_evidence());
  EnvSpec levels = spec;
  SetEvidenceLevels(levels, 4);
  const std::vector<double>& llr = levels.evidence_bin_llr;
  const int a = spec.base_actions(), o = spec.observation_size();
  VecEnv env(spec, 1, 5);
  std::vector<float> obs(o);
  // The belief the slot makes of the agent's posterior, against the view it should be.
  const auto expect_view = [&](int s, std::vector<double> view, const char* when) {
    env.WriteObservation(s, obs.data());
    const double top = *std::max_element(view.begin(), view.end());
    const int pick = static_cast<int>(std::max_element(view.begin(), view.end()) - view.begin());
    for (int i = 0; i < 4; ++i) {
      const double belief = 10.0 * obs[o - 4 + i] + std::log(std::max(obs[i], 1e-12f));
      EXPECT_NEAR(belief, view[i] - top - (i == pick ? 0.0 : 1.0), 1e-5) << when << ", slot " << s << ", process " << i;
    }
  };
  expect_view(0, {0, 0, 0, 0}, "before any sample");  // a uniform prior: process 0 first
  env.Step(std::vector<int32_t>{0, 2});               // agent 0 samples 0, agent 1 samples 2
  env.Step(std::vector<int32_t>{3 * a, 1 * a});       // levels 3 and 1
  // Slot 0: its own level 3 and agent 1's level 1 both at process 0 (where the view sent agent 1).
  expect_view(0, {llr[3] + llr[1], 0, 0, 0}, "after a round");
  // Slot 1 the same: its own level 1 at process 0 too, although it sampled process 2.
  expect_view(1, {llr[3] + llr[1], 0, 0, 0}, "after a round");
  EXPECT_NE(SpecFromText(body + " pooled_code_view: true").Describe().find("+pooled-view"), std::string::npos);
  try {
    SpecFromText("num_processes: 4 messages: LEARNED_SYMBOLS symbol_bits: 2 pooled_code_view: true");
    ADD_FAILURE() << "pooled_code_view without symbols_after_sample was accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("pooled_code_view"), std::string::npos) << e.what();
  }
  try {
    SpecFromText(body + " pooled_code_view: true channel { delay: 1 }");
    ADD_FAILURE() << "pooled_code_view on a late channel was accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("without loss or delay"), std::string::npos) << e.what();
  }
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
