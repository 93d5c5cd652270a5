// messages: QUANTIZED_EVIDENCE: the bins, the symbols that carry them, and the evidence a peer
// reads from them.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "env/config.h"
#include "env/env_spec.h"
#include "env/rng.h"
#include "env/vec_env.h"
#include "evaluation/eval_stats.h"
#include "policies/classical_policies.h"
#include "tests/test_util.h"

namespace marla {
namespace {

using testing::SpecFromText;

double Phi(double z) { return 0.5 * std::erfc(-z / std::sqrt(2.0)); }

TEST(QuantizedEvidenceTest, OneBitSaysAboveOrBelowHalfTheMeanWithItsExactRatio) {
  const EnvSpec spec = SpecFromText("num_processes: 10 anomaly_mean: 1.0 noise_std: 1.5 messages: QUANTIZED_EVIDENCE");
  ASSERT_EQ(spec.evidence_bits, 1);
  ASSERT_EQ(spec.evidence_edges.size(), 1u);
  EXPECT_NEAR(spec.evidence_edges[0], 0.5, 1e-12);
  // P(o >= mu/2 | anomalous) = Phi(mu / 2 sigma), and the same below for a normal process.
  const double above = Phi(1.0 / 3.0);
  ASSERT_EQ(spec.evidence_bin_llr.size(), 2u);
  EXPECT_NEAR(spec.evidence_bin_llr[1], std::log(above / (1.0 - above)), 1e-12);
  EXPECT_NEAR(spec.evidence_bin_llr[0], -spec.evidence_bin_llr[1], 1e-12);
  EXPECT_EQ(spec.EvidenceBin(0.49), 0);
  EXPECT_EQ(spec.EvidenceBin(0.5), 1);
}

TEST(QuantizedEvidenceTest, BinsHoldTheirMassUnderBothHypotheses) {
  // Drawn samples land in each bin as often as the ratios say: P(bin | normal) from the draws of
  // N(0, sigma^2), and P(bin | anomalous) = P(bin | normal) * exp(llr) from those of N(mu, sigma^2).
  for (int bits = 1; bits <= 3; ++bits) {
    const EnvSpec spec = SpecFromText(
        "num_processes: 10 anomaly_mean: 1.0 noise_std: 1.5 "
        "messages: QUANTIZED_EVIDENCE evidence_bits: " +
        std::to_string(bits));
    const int bins = 1 << bits;
    ASSERT_EQ(static_cast<int>(spec.evidence_bin_llr.size()), bins);
    constexpr int kDraws = 400000;
    std::vector<double> normal(bins, 0.0), anomalous(bins, 0.0);
    Rng rng(1234 + bits);
    for (int t = 0; t < kDraws; ++t) {
      const double z = rng.Normal();
      normal[spec.EvidenceBin(1.5 * z)] += 1.0 / kDraws;
      anomalous[spec.EvidenceBin(1.0 + 1.5 * z)] += 1.0 / kDraws;
    }
    double total = 0.0;
    for (int b = 0; b < bins; ++b) {
      // Equal mass under N(mu/2, sigma^2) makes each bin neither rare nor certain; 5 standard errors.
      const double tolerance = 5.0 * std::sqrt(0.25 / kDraws);
      EXPECT_NEAR(anomalous[b], normal[b] * std::exp(spec.evidence_bin_llr[b]), tolerance)
          << bits << " bits, bin " << b;
      total += normal[b];
    }
    EXPECT_NEAR(total, 1.0, 1e-9);
  }
}

TEST(QuantizedEvidenceTest, MessagesCountTheirBits) {
  const auto bits = [](const std::string& extra) {
    return SpecFromText("num_processes: 10 messages: QUANTIZED_EVIDENCE " + extra).message_bits();
  };
  EXPECT_EQ(bits(""), 5);                  // 20 sampled-and-bin symbols + 10 declarations
  EXPECT_EQ(bits("evidence_bits: 2"), 6);  // 40 + 10
  EXPECT_EQ(bits("evidence_bits: 3"), 7);  // 80 + 10
  EXPECT_EQ(SpecFromText("num_processes: 10 messages: LAST_ACTION").message_bits(), 5);
}

// Runs fusion through a lossy three-agent team and replays, from what each agent received, the
// evidence its observation must hold.
TEST(QuantizedEvidenceTest, ObservationHoldsTheSumOfTheReceivedBinsRatios) {
  const EnvSpec spec = SpecFromText(
      "num_processes: 5 num_agents: 3 messages: QUANTIZED_EVIDENCE evidence_bits: 2 channel { loss: 0.3 }");
  const int m = 5, k_agents = 3, envs = 4;
  ASSERT_EQ(spec.observation_size(), m + (k_agents - 1) * (m + 1) + m);
  VecEnv env(spec, envs, 99, 60);
  auto policy = MakeClassicalPolicy("fusion:0.95", spec, 1);
  const size_t slots = static_cast<size_t>(envs) * k_agents;
  std::vector<double> replay(slots * m, 0.0);
  std::vector<int64_t> episode(envs);
  for (int e = 0; e < envs; ++e) episode[e] = env.episode_index(e);
  std::vector<int32_t> actions(slots), declarations(slots);
  std::vector<float> obs(slots * spec.observation_size());
  int bins_read = 0, symbols_checked = 0;
  while (env.any_live()) {
    policy->Act(env, actions, declarations);
    env.Step(actions, declarations);
    for (int e = 0; e < envs; ++e) {
      if (!env.live(e)) continue;
      if (episode[e] != env.episode_index(e)) {
        episode[e] = env.episode_index(e);
        std::fill_n(&replay[static_cast<size_t>(e) * k_agents * m], k_agents * m, 0.0);
        continue;  // a new episode: nothing received yet
      }
      for (int k = 0; k < k_agents; ++k) {
        const int s = e * k_agents + k;
        if (env.last_sampled(s) >= 0) {
          // What it sent this round: the process and the bin of the value it saw.
          int bin = 0;
          for (double edge : spec.evidence_edges) bin += env.last_observation(s) >= edge ? 1 : 0;
          EXPECT_EQ(env.message_symbol(s), bin * m + env.last_sampled(s));
          ++symbols_checked;
        }
        if (!env.active(s)) continue;
        for (int j = 0; j < k_agents; ++j) {
          const int32_t symbol = j == k ? kNoMessage : env.received_symbol(s, j);
          if (symbol < 0 || symbol >= 4 * m) continue;  // nothing, or a declaration
          replay[static_cast<size_t>(s) * m + symbol % m] += spec.evidence_bin_llr[symbol / m];
          ++bins_read;
        }
      }
    }
    env.WriteObservations(obs);
    for (size_t s = 0; s < slots; ++s) {
      if (!env.active(static_cast<int>(s))) continue;
      const float* evidence = &obs[s * spec.observation_size() + m + (k_agents - 1) * (m + 1)];
      for (int i = 0; i < m; ++i) {
        const double expected = std::clamp(replay[s * m + i] / 10.0, -5.0, 5.0);
        ASSERT_NEAR(evidence[i], expected, 1e-6) << "slot " << s << " process " << i;
      }
    }
  }
  EXPECT_GT(bins_read, 1000);
  EXPECT_GT(symbols_checked, 1000);
}

TEST(QuantizedEvidenceTest, ConfigRefusesWhatTheSchemeCannotMean) {
  const auto refused = [](const std::string& env_body, const std::string& field) {
    try {
      SpecFromText(env_body);
    } catch (const ConfigError& e) {
      return std::string(e.what()).find(field) != std::string::npos;
    }
    return false;
  };
  EXPECT_TRUE(refused("messages: LAST_ACTION evidence_bits: 1", "evidence_bits"));
  EXPECT_TRUE(refused("messages: QUANTIZED_EVIDENCE evidence_bits: 0", "evidence_bits"));
  EXPECT_TRUE(refused("messages: QUANTIZED_EVIDENCE evidence_bits: 5", "evidence_bits"));
  EXPECT_TRUE(refused("num_processes: 4096 messages: QUANTIZED_EVIDENCE evidence_bits: 4", "16 bits"));
  EXPECT_TRUE(refused("messages: QUANTIZED_EVIDENCE peer_sample_counts: true", "peer_sample_counts"));
  EXPECT_NO_THROW(SpecFromText("messages: QUANTIZED_EVIDENCE channel { loss: 0.1 delay: 2 }"));
}

// The point of the scheme: fusion that folds in the peers' bins beats fusion on LAST_ACTION, on
// the same episodes (same seed: same anomalies and noise streams).
TEST(QuantizedEvidenceTest, FusionOnTheBinsBeatsFusionOnLastAction) {
  const EnvSpec quantized = SpecFromText("num_processes: 10 messages: QUANTIZED_EVIDENCE");
  const EnvSpec last_action = SpecFromText("num_processes: 10 messages: LAST_ACTION peer_evidence: false");
  EvalOptions options;
  options.episodes = 4000;
  options.seed = 77;
  const EvalSummary bins = Evaluate(quantized, *MakeClassicalPolicy("fusion:0.95", quantized, 1), options);
  const EvalSummary actions = Evaluate(last_action, *MakeClassicalPolicy("fusion:0.95", last_action, 1), options);
  const MeanCi d = PairedDifference(bins, actions);
  EXPECT_LT(d.mean + d.ci95, 0.0) << "quantized minus last action " << d.mean << " ± " << d.ci95;
}

}  // namespace
}  // namespace marla
