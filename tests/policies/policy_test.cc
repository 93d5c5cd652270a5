// Statistical tests of the classical policies. Fixed seeds; tolerances are multiples of the
// standard error, so a correct implementation fails with negligible probability while a wrong
// belief update or stopping rule (which moves these numbers by many standard errors) fails.
#include "evaluation/policy.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include "comparison/make_policy.h"
#include "env/vec_env.h"
#include "evaluation/eval_stats.h"
#include "policies/classical_policies.h"
#include "tests/test_util.h"

namespace marla {
namespace {

using marla::testing::SpecFromText;

EvalSummary EvalRun(const EnvSpec& spec, const std::string& policy, int64_t episodes, uint64_t seed = 1) {
  auto p = MakePolicy(policy, spec, seed);
  EvalOptions options;
  options.episodes = episodes;
  options.seed = seed;
  return Evaluate(spec, *p, options);
}

TEST(PolicyTest, SingleAgentTwoHypothesesMatchesWald) {
  // M = 2, one agent: every sample adds an i.i.d. N(+-D, 2D) increment to the log posterior
  // ratio, D = mu^2 / (2 sigma^2), and threshold:P is Wald's SPRT with boundaries +-A,
  // A = log(P / (1 - P)). Wald's approximation ignores the overshoot R; Lorden's bound
  // E[R] <= E[X^2] / E[X] = D + 2 bounds it. So with error rate a:
  //   ((1 - a) A - a (A + R)) / D  <=  E[N]  <=  ((1 - a)(A + R) - a A) / D.
  const EnvSpec spec = SpecFromText("num_processes: 2 num_agents: 1 messages: NONE horizon: 100000");
  for (double p : {0.9, 0.99, 0.999}) {
    SCOPED_TRACE(p);
    const EvalSummary s = EvalRun(spec, "threshold:" + std::to_string(p), 40000, 3);
    const double d = 1.0 / (2 * 1.5 * 1.5), a_bound = std::log(p / (1 - p)), r = d + 2;
    const double alpha = s.agents[0].error_rate.mean;
    const double wald = (1 - 2 * alpha) * a_bound / d;
    const double lower = ((1 - alpha) * a_bound - alpha * (a_bound + r)) / d;
    const double upper = ((1 - alpha) * (a_bound + r) - alpha * a_bound) / d;
    const double ass = s.agents[0].avg_samples.mean, se = s.agents[0].avg_samples.ci95 / 1.96;
    std::printf("P=%g: ASS %.2f, Wald %.2f, bounds [%.2f, %.2f], error %.5f\n", p, ass, wald, lower, upper, alpha);
    EXPECT_GE(ass, std::min(wald, lower) - 4 * se);
    EXPECT_LE(ass, upper + 4 * se);
    // Stopping at posterior >= P makes the error probability E[1 - P_declared] <= 1 - P.
    EXPECT_LE(alpha, (1 - p) + 4 * std::sqrt((1 - p) * p / 40000));
  }
}

TEST(PolicyTest, DeclarationsAreCalibrated) {
  // Among declarations made with posterior q in a bin, the fraction correct is about q. A
  // short horizon forces declarations at every confidence level.
  const EnvSpec spec = SpecFromText("num_processes: 5 num_agents: 1 messages: NONE horizon: 12");
  VecEnv env(spec, 256, 5, 60000);
  auto policy = MakePolicy("threshold:0.97", spec, 5);
  std::vector<int32_t> actions(256), decl(256);
  std::vector<double> conf_sum(10), n(10), correct(10);
  while (env.any_live()) {
    policy->Act(env, actions, decl);
    env.Step(actions, decl);
    for (int f = 0; f < env.finished_count(); ++f) {
      const double q = env.finished_confidence(f, 0);
      const int bin = std::min(9, static_cast<int>(q * 10));
      conf_sum[bin] += q;
      n[bin] += 1;
      correct[bin] += env.finished_declaration(f, 0) == env.finished(f).anomaly;
    }
  }
  int bins_checked = 0;
  for (int b = 0; b < 10; ++b) {
    if (n[b] < 300) continue;
    const double q = conf_sum[b] / n[b], frac = correct[b] / n[b];
    EXPECT_NEAR(frac, q, 4 * std::sqrt(q * (1 - q) / n[b]) + 1e-3) << "bin " << b << " n " << n[b];
    ++bins_checked;
  }
  EXPECT_GE(bins_checked, 5);
}

TEST(PolicyTest, ReproducesTheIndependentSimulation) {
  // Reference: an independent simulation of the same model, 100,000 episodes per point
  // (M = 10, K = 2 independent, no messages): error / ASS per agent.
  const EnvSpec spec = SpecFromText("num_processes: 10 messages: NONE");
  struct Point {
    double p, error, ass;
  };
  const int64_t n = 20000, ref_n = 100000;
  for (const Point& ref : {Point{0.9, 0.0711, 54.5}, Point{0.99, 0.0083, 70.3}, Point{0.999, 0.0026, 81.2}}) {
    SCOPED_TRACE(ref.p);
    const EvalSummary s = EvalRun(spec, "threshold:" + std::to_string(ref.p), n, 11);
    for (const auto& agent : s.agents) {
      const double err_se = std::sqrt(ref.error * (1 - ref.error) * (1.0 / n + 1.0 / ref_n));
      EXPECT_NEAR(agent.error_rate.mean, ref.error, 4 * err_se + 1e-4);
      const double sd = agent.avg_samples.ci95 / 1.96 * std::sqrt(static_cast<double>(n));
      EXPECT_NEAR(agent.avg_samples.mean, ref.ass, 4 * sd * std::sqrt(1.0 / n + 1.0 / ref_n));
    }
  }
}

TEST(PolicyTest, FusionAndPoolingSaveSamplesAtEqualThreshold) {
  const EnvSpec spec = SpecFromText("num_processes: 10");
  const EvalSummary threshold = EvalRun(spec, "threshold:0.99", 20000);
  const EvalSummary fusion = EvalRun(spec, "fusion:0.99", 20000);
  const EvalSummary pooled = EvalRun(spec, "pooled:0.99", 20000);
  const double t = threshold.agents[0].avg_samples.mean, f = fusion.agents[0].avg_samples.mean,
               p = pooled.agents[0].avg_samples.mean;
  // Fusion stops a follower early on its peer's declaration (about a third fewer samples);
  // pooling halves the samples needed (two observations per step into one posterior).
  EXPECT_LT(f, 0.75 * t);
  EXPECT_GT(f, 0.55 * t);
  EXPECT_LT(p, 0.6 * t);
  EXPECT_LE(fusion.agents[0].error_rate.mean, 0.01 + fusion.agents[0].error_rate.ci95);
  EXPECT_LT(pooled.bayes_risk.mean, fusion.bayes_risk.mean);
  EXPECT_LT(fusion.bayes_risk.mean, threshold.bayes_risk.mean);
  EXPECT_FALSE(MakePolicy("pooled:0.9", spec, 1)->decentralized());
  EXPECT_TRUE(MakePolicy("fusion:0.9", spec, 1)->decentralized());
}

TEST(PolicyTest, PooledAgentsStopTogether) {
  const EnvSpec spec = SpecFromText("num_processes: 6 num_agents: 3");
  const EvalSummary s = EvalRun(spec, "pooled:0.99", 5000);
  EXPECT_DOUBLE_EQ(s.agents[0].avg_samples.mean, s.agents[1].avg_samples.mean);
  EXPECT_DOUBLE_EQ(s.agents[0].avg_samples.mean, s.agents[2].avg_samples.mean);
}

TEST(PolicyTest, RandomSamplingNeedsMoreSamples) {
  const EnvSpec spec = SpecFromText("num_processes: 10 messages: NONE");
  const EvalSummary threshold = EvalRun(spec, "threshold:0.9", 5000);
  const EvalSummary random = EvalRun(spec, "random:0.9", 5000);
  EXPECT_GT(random.agents[0].avg_samples.mean, 1.5 * threshold.agents[0].avg_samples.mean);
}

TEST(PolicyTest, NotMineLetsRestrictedAgentsStop) {
  // No overlap, NOT_MINE: the agent without the anomaly learns "not mine"; nobody needs the
  // horizon. Under ARGMAX_POSTERIOR the same agent can never reach P on one process it cannot
  // sample, and runs to the horizon.
  const EnvSpec not_mine = SpecFromText("layout: NO_OVERLAP declaration: NOT_MINE");
  const EvalSummary s = EvalRun(not_mine, "threshold:0.99", 5000);
  EXPECT_LT(s.horizon_rate.mean, 0.02);
  for (const auto& a : s.agents) EXPECT_LT(a.error_rate.mean, 0.02);
  EXPECT_LT(s.anomaly_missed_rate.mean, 0.02);
  const EnvSpec argmax = SpecFromText("layout: NO_OVERLAP declaration: ARGMAX_POSTERIOR");
  EXPECT_GT(EvalRun(argmax, "threshold:0.99", 2000).horizon_rate.mean, 0.9);
  // Fusion rescues the agent without the anomaly: it adopts its peer's declaration.
  const EvalSummary fusion = EvalRun(argmax, "fusion:0.99", 2000);
  EXPECT_LT(fusion.horizon_rate.mean, 0.05);
  for (const auto& a : fusion.agents) EXPECT_LT(a.error_rate.mean, 0.03);
}

// With the channel at its defaults (nothing lost, nothing late) the rules play exactly as they
// did before the channel existed: these numbers were measured without it, to the last bit.
TEST(PolicyTest, PerfectChannelChangesNothing) {
  for (const char* channel : {"", "channel { loss: 0 delay: 0 }"}) {
    SCOPED_TRACE(channel);
    const EnvSpec spec = SpecFromText(std::string("num_processes: 10 ") + channel);
    const EvalSummary fusion = EvalRun(spec, "fusion:0.9", 4000, 23);
    std::printf("fusion:0.9 risk %.17g samples %.17g error %.17g\n", fusion.bayes_risk.mean,
                fusion.agents[0].avg_samples.mean, fusion.agents[1].error_rate.mean);
    EXPECT_EQ(fusion.bayes_risk.mean, 0.80223249999999779);
    EXPECT_EQ(fusion.agents[0].avg_samples.mean, 34.667250000000003);
    EXPECT_EQ(fusion.agents[1].error_rate.mean, 0.0545);
  }
}

// Losses delay when a follower hears its leader's declaration (it is resent every round until
// it gets through), so fusion's risk rises with the loss, paired on the same episodes (the loss
// draws never touch the samples), and stays below that of hearing nothing at all.
TEST(PolicyTest, FusionDegradesWithChannelLossButBeatsNoMessages) {
  std::vector<EvalSummary> runs;
  for (const char* env : {"", "channel { loss: 0.5 }", "channel { loss: 0.9 }", "messages: NONE"}) {
    runs.push_back(EvalRun(SpecFromText(std::string("num_processes: 10 ") + env), "fusion:0.9", 20000, 29));
  }
  for (size_t i = 1; i < runs.size(); ++i) {
    SCOPED_TRACE(i);
    const MeanCi worse = PairedDifference(runs[i], runs[i - 1]);
    std::printf("fusion:0.9 risk %.4f +- %.4f; minus the previous %+.4f +- %.4f\n", runs[i].bayes_risk.mean,
                runs[i].bayes_risk.ci95, worse.mean, worse.ci95);
    EXPECT_GT(worse.mean - worse.ci95, 0.0);
  }
}

TEST(PolicyTest, BadPolicySpecsAreRejected) {
  const EnvSpec spec = SpecFromText("");
  for (const char* bad : {"threshold", "threshold:", "threshold:1", "threshold:0", "threshold:abc", "fusion:-0.5",
                          "pooled:0.9x", "magic:0.9", "threshold:nan"}) {
    EXPECT_THROW(MakePolicy(bad, spec, 1), PolicySpecError) << bad;
  }
  try {
    MakePolicy("threshold:1.5", spec, 1);
  } catch (const PolicySpecError& e) {
    EXPECT_NE(std::string(e.what()).find("1.5"), std::string::npos) << e.what();
  }
}

// What fusion-code sent over some rounds: reports, declarations, and the bins reported (bit b).
struct CodeSent {
  int reports = 0, declared = 0, bins = 0;
};

// Plays fusion-code:0.95 on 8 envs of `spec` (2 agents) for `rounds` rounds and checks every
// symbol an active agent sends against the code of `bits` bits a sample: b M + i for its last
// sample, of process i, in bin b of QUANTIZED_EVIDENCE's bins of `bits` bits (the last symbol
// before its first sample), and 2^bits M + d for declaration d.
void PlayFusionCode(const EnvSpec& spec, int bits, int rounds, CodeSent* sent) {
  const int m = spec.num_processes;
  EnvSpec bins = spec;
  SetEvidenceBins(bins, bits);
  auto rule = MakeClassicalPolicy("fusion-code:0.95", spec, 1);
  VecEnv env(spec, 8, 3);
  std::vector<int32_t> actions(16, 0), declarations(16, kRuleDeclaration);
  for (int step = 0; step < rounds; ++step) {
    std::vector<int> last(16), was_active(16);
    std::vector<double> value(16);
    for (int s = 0; s < 16; ++s)
      last[s] = env.last_sampled(s), value[s] = env.last_observation(s), was_active[s] = env.active(s);
    rule->Act(env, actions, declarations);
    for (int s = 0; s < 16; ++s) {
      if (!was_active[s]) continue;
      const int32_t symbol = spec.ActionSymbol(actions[s]), base = spec.BaseAction(actions[s]);
      if (base < m) {
        const int bin = bins.EvidenceBin(value[s]);
        const int32_t expected = last[s] < 0 ? spec.learned_symbols() - 1 : bin * m + last[s];
        ASSERT_EQ(symbol, expected) << "slot " << s << " step " << step;
        if (last[s] >= 0) ++sent->reports, sent->bins |= 1 << bin;
      } else {
        ASSERT_EQ(symbol, (1 << bits) * m + (base - m)) << "slot " << s << " step " << step;
        ++sent->declared;
      }
    }
    env.Step(actions, declarations);
  }
}

// fusion-code: each sampling agent sends its last sample's report b M + i, a stopping one its
// declaration 2^Q M + d, and the team beats the threshold rule on the same episodes (it reads the
// reports); a larger alphabet holds more bits of each sample, which beat one; an alphabet too
// small for the code is refused, naming the symbols needed.
TEST(PolicyTest, FusionCodeSendsItsLastSampleAndBeatsThreshold) {
  const EnvSpec spec = SpecFromText("num_processes: 5 messages: LEARNED_SYMBOLS symbol_bits: 4 declaration: LEARNED");
  auto rule = MakeClassicalPolicy("fusion-code:0.95", spec, 1);
  CodeSent one_bit;
  ASSERT_NO_FATAL_FAILURE(PlayFusionCode(spec, 1, 400, &one_bit));
  EXPECT_GT(one_bit.reports, 100);
  EXPECT_GT(one_bit.declared, 10);
  EvalOptions options;
  options.episodes = 3000;
  options.seed = 77;
  const EvalSummary coded = Evaluate(spec, *rule, options);
  const EvalSummary alone = Evaluate(spec, *MakeClassicalPolicy("threshold:0.95", spec, 1), options);
  const MeanCi d = PairedDifference(coded, alone);
  EXPECT_LT(d.mean + d.ci95, 0.0) << "fusion-code minus threshold " << d.mean << " ± " << d.ci95;
  // 64 symbols over 5 processes hold a code of 3 bits a sample ((8 + 1) 5 + 1 = 46), not of 4 (86).
  const EnvSpec wide = SpecFromText("num_processes: 5 messages: LEARNED_SYMBOLS symbol_bits: 6 declaration: LEARNED");
  CodeSent three_bit;
  ASSERT_NO_FATAL_FAILURE(PlayFusionCode(wide, 3, 200, &three_bit));
  EXPECT_EQ(three_bit.bins, 0xff) << "every one of the 8 bins reported";
  auto wide_rule = MakeClassicalPolicy("fusion-code:0.95", wide, 1);
  const EvalSummary three_bits = Evaluate(wide, *wide_rule, options);
  const MeanCi more = PairedDifference(three_bits, coded);  // the same episodes, 3 bits a report against 1
  EXPECT_LT(more.mean + more.ci95, 0.0) << "3 bits minus 1 bit " << more.mean << " ± " << more.ci95;
  try {
    MakeClassicalPolicy("fusion-code:0.95", SpecFromText("num_processes: 6 messages: LEARNED_SYMBOLS symbol_bits: 4"),
                        1);
    ADD_FAILURE() << "16 symbols cannot hold the code over 6 processes";
  } catch (const PolicySpecError& e) {
    EXPECT_NE(std::string(e.what()).find("at least 19 symbols"), std::string::npos) << e.what();
  }
}

// Under symbols_after_sample fusion-code reports each sample in the round it was taken, so it
// plays exactly as fusion under QUANTIZED_EVIDENCE with its code's bits, episode by episode, and
// beats the same code sent a round late.
TEST(PolicyTest, FusionCodeAfterTheSamplePlaysAsQuantizedEvidence) {
  const std::string body = "num_processes: 10 declaration: LEARNED ";
  const EnvSpec late = SpecFromText(body + "messages: LEARNED_SYMBOLS symbol_bits: 5");
  const EnvSpec after = SpecFromText(body + "messages: LEARNED_SYMBOLS symbol_bits: 5 symbols_after_sample: true");
  const EnvSpec quantized = SpecFromText(body + "messages: QUANTIZED_EVIDENCE evidence_bits: 1");
  EvalOptions options;
  options.episodes = 20000;
  options.seed = 77;
  const EvalSummary now = Evaluate(after, *MakeClassicalPolicy("fusion-code:0.95", after, 1), options);
  const EvalSummary bins = Evaluate(quantized, *MakeClassicalPolicy("fusion:0.95", quantized, 1), options);
  const EvalSummary lagged = Evaluate(late, *MakeClassicalPolicy("fusion-code:0.95", late, 1), options);
  ASSERT_EQ(now.episode_bayes_risk.size(), 20000u);
  EXPECT_EQ(now.episode_bayes_risk, bins.episode_bayes_risk);
  const MeanCi d = PairedDifference(now, lagged);
  EXPECT_LT(d.mean + d.ci95, 0.0) << "in its round minus a round late " << d.mean << " ± " << d.ci95;
}

// fusion-code-compact at 5 bits and M = 10: three levels of each sample (30 reports) and two stop
// symbols. It beats fusion-code's two levels on the same episodes, and a peer that heard
// "I declare the process I reported last" stops on what it folds in as fusion's declaration.
TEST(PolicyTest, FusionCodeCompactSendsThreeLevelsAtFiveBitsAndBeatsTheTwoLevelCode) {
  const std::string body = "num_processes: 10 declaration: LEARNED messages: LEARNED_SYMBOLS ";
  const EnvSpec after = SpecFromText(body + "symbol_bits: 5 symbols_after_sample: true");
  EvalOptions options;
  options.episodes = 20000;
  options.seed = 77;
  const EvalSummary compact = Evaluate(after, *MakeClassicalPolicy("fusion-code-compact:0.95", after, 1), options);
  const EvalSummary two_levels = Evaluate(after, *MakeClassicalPolicy("fusion-code:0.95", after, 1), options);
  const MeanCi d = PairedDifference(compact, two_levels);
  EXPECT_LT(d.mean + d.ci95, 0.0) << "compact minus fusion-code " << d.mean << " ± " << d.ci95;

  // The symbols it sends: reports below 30 in the symbol phase, 30 or 31 with a stop.
  VecEnv env(after, 1, 5, 1);
  auto policy = MakeClassicalPolicy("fusion-code-compact:0.95", after, 1);
  std::vector<int32_t> actions(2), declarations(2);
  bool saw_stop = false;
  while (env.any_live()) {
    policy->Act(env, actions, declarations);
    for (int k = 0; k < 2; ++k) {
      if (!env.active(k)) continue;
      const int32_t symbol = after.ActionSymbol(actions[k]), base = after.BaseAction(actions[k]);
      if (env.symbol_phase()) {
        EXPECT_LT(symbol, 30);
        EXPECT_EQ(symbol % 10, env.last_sampled(k));
      } else if (base >= 10) {
        EXPECT_EQ(symbol, base - 10 == env.last_sampled(k) ? 30 : 31);
        saw_stop = true;
      }
    }
    env.Step(actions, declarations);
  }
  EXPECT_TRUE(saw_stop);

  // Without symbols_after_sample, or with too few symbols, the code is refused, saying why.
  for (const std::string& other : {body + "symbol_bits: 5", body + "symbol_bits: 4 symbols_after_sample: true"}) {
    const EnvSpec spec = SpecFromText(other);
    try {
      MakeClassicalPolicy("fusion-code-compact:0.95", spec, 1);
      ADD_FAILURE() << "accepted " << spec.Describe();
    } catch (const PolicySpecError& e) {
      EXPECT_NE(std::string(e.what()).find("symbols_after_sample and at least 2M + 2 = 22 symbols"), std::string::npos)
          << e.what();
    }
  }
}

// pooled-code at 5 bits and M = 10: each symbol is one of 32 levels of a sample, read against the
// process its sender samples by the common view. On a reliable channel it plays pooled:P on
// quantized samples: near the pooled bound, ahead of fusion-code-compact by a paired CI; every
// symbol is the level of the value its sender just saw, and the agents stop at the same round.
TEST(PolicyTest, PooledCodeSendsOnlyLevelsAndPlaysNearThePooledBound) {
  const std::string body = "num_processes: 10 declaration: LEARNED messages: LEARNED_SYMBOLS ";
  const EnvSpec after = SpecFromText(body + "symbol_bits: 5 symbols_after_sample: true");
  EvalOptions options;
  options.episodes = 20000;
  options.seed = 77;
  const EvalSummary code = Evaluate(after, *MakeClassicalPolicy("pooled-code:0.95", after, 1), options);
  const EvalSummary compact = Evaluate(after, *MakeClassicalPolicy("fusion-code-compact:0.95", after, 1), options);
  const EvalSummary pooled = Evaluate(after, *MakeClassicalPolicy("pooled:0.95", after, 1), options);
  EXPECT_TRUE(MakeClassicalPolicy("pooled-code:0.95", after, 1)->decentralized());
  const MeanCi ahead = PairedDifference(code, compact);
  EXPECT_LT(ahead.mean + ahead.ci95, 0.0) << "pooled-code minus compact " << ahead.mean << " ± " << ahead.ci95;
  // What 32 levels lose against raw samples: a few thousandths (0.005 measured), not 0.02.
  const MeanCi lost = PairedDifference(code, pooled);
  EXPECT_LT(lost.mean, 0.02) << "pooled-code minus pooled " << lost.mean << " ± " << lost.ci95;

  EnvSpec levels = after;
  SetEvidenceLevels(levels, 32);
  VecEnv env(after, 1, 5, 1);
  auto policy = MakeClassicalPolicy("pooled-code:0.95", after, 1);
  std::vector<int32_t> actions(2), declarations(2);
  int symbols_sent = 0;
  while (env.any_live()) {
    policy->Act(env, actions, declarations);
    if (env.symbol_phase()) {
      for (int k = 0; k < 2; ++k) {
        if (!env.active(k)) continue;
        EXPECT_EQ(after.BaseAction(actions[k]), 0);
        EXPECT_EQ(after.ActionSymbol(actions[k]), levels.EvidenceBin(env.last_observation(k)));
        ++symbols_sent;
      }
    } else {
      ASSERT_TRUE(env.active(0) && env.active(1)) << "one agent stopped before the other";
      const int32_t base0 = after.BaseAction(actions[0]), base1 = after.BaseAction(actions[1]);
      EXPECT_EQ(base0 >= 10, base1 >= 10) << "the agents did not stop at the same round";
      EXPECT_EQ(base0, base1) << "the common view sent the agents to different processes";
      for (int k = 0; k < 2 && env.last_sampled(k) >= 0; ++k) {  // the level of its last sample
        EXPECT_EQ(after.ActionSymbol(actions[k]), levels.EvidenceBin(env.last_observation(k)));
      }
    }
    env.Step(actions, declarations);
  }
  EXPECT_GT(symbols_sent, 0);

  // env.pooled_code_view is the view the rule keeps: the process where the slot plus the
  // agent's log posterior is largest is the one the rule samples, every round of 50 episodes.
  const EnvSpec viewed = SpecFromText(body + "symbol_bits: 5 symbols_after_sample: true pooled_code_view: true");
  VecEnv view_env(viewed, 4, 9, 50);
  auto viewer = MakeClassicalPolicy("pooled-code:0.95", viewed, 1);
  std::vector<int32_t> view_actions(8), view_declarations(8);
  std::vector<float> obs(viewed.observation_size());
  int compared = 0;
  while (view_env.any_live()) {
    viewer->Act(view_env, view_actions, view_declarations);
    for (int s = 0; s < 8 && !view_env.symbol_phase(); ++s) {
      if (!view_env.active(s) || viewed.BaseAction(view_actions[s]) >= 10) continue;
      view_env.WriteObservation(s, obs.data());
      const float* slot = obs.data() + obs.size() - 10;
      int best = 0;
      for (int i = 1; i < 10; ++i) {
        const auto belief = [&](int p) { return 10.0 * slot[p] + std::log(std::max(obs[p], 1e-12f)); };
        if (belief(i) > belief(best)) best = i;
      }
      ASSERT_EQ(best, viewed.BaseAction(view_actions[s])) << "slot " << s << ", round " << compared;
      ++compared;
    }
    view_env.Step(view_actions, view_declarations);
  }
  EXPECT_GT(compared, 1000);

  // Without symbols_after_sample, on another scheme, or on a lossy channel, it is refused, saying why.
  const std::pair<std::string, std::string> refused[] = {
      {body + "symbol_bits: 5", "LEARNED_SYMBOLS with symbols_after_sample"},
      {"num_processes: 10", "LEARNED_SYMBOLS with symbols_after_sample"},
      {body + "symbol_bits: 5 symbols_after_sample: true channel { loss: 0.05 }", "without loss or delay"}};
  for (const auto& [other, why] : refused) {
    const EnvSpec spec = SpecFromText(other);
    try {
      MakeClassicalPolicy("pooled-code:0.95", spec, 1);
      ADD_FAILURE() << "accepted " << spec.Describe();
    } catch (const PolicySpecError& e) {
      EXPECT_NE(std::string(e.what()).find(why), std::string::npos) << e.what();
    }
  }
}

}  // namespace
}  // namespace marla
