#include "policies/classical_policies.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <vector>

#include "env/config.h"
#include "env/rng.h"
#include "evaluation/policy.h"
#include "policies/aif_policy.h"
#include "policies/pooled_code_policy.h"
#include "policies/threshold_decision.h"

namespace marla {

void EpisodeStreams::Sync(const VecEnv& env) {
  const int k_agents = env.num_agents();
  const size_t slots = static_cast<size_t>(env.num_envs()) * k_agents;
  if (rng_.size() != slots) {
    rng_.assign(slots, Rng());
    episode_.assign(env.num_envs(), -1);
  }
  ForEachLiveEnv(env, [&](int e) {
    if (episode_[e] == env.episode_index(e)) return;
    episode_[e] = env.episode_index(e);
    for (int k = 0; k < k_agents; ++k) {
      rng_[e * k_agents + k].Seed(DeriveSeed(seed_, static_cast<uint64_t>(episode_[e]), k, stream_));
    }
  });
}

namespace {

class ThresholdPolicy : public TeamPolicy {
 public:
  ThresholdPolicy(std::string name, double p) : name_(std::move(name)), p_(p) {}
  std::string name() const override { return name_; }
  void Act(const VecEnv& env, std::span<int32_t> actions, std::span<int32_t> declarations) override {
    if (SendSymbolZero(env, actions)) return;
    ForEachActiveSlot(env, [&](int s, int, int k) {
      const BeliefSummary b = SummarizeBelief(env.spec(), k, env.weights(s), env.weight_sum(s));
      DecideThreshold(env, s, b, p_, actions, declarations);
    });
  }

 private:
  std::string name_;
  double p_;
};

class RandomPolicy : public TeamPolicy {
 public:
  RandomPolicy(std::string name, double p, uint64_t seed) : name_(std::move(name)), p_(p), streams_(seed, 0x5A3D) {}
  std::string name() const override { return name_; }
  void Act(const VecEnv& env, std::span<int32_t> actions, std::span<int32_t> declarations) override {
    if (SendSymbolZero(env, actions)) return;
    streams_.Sync(env);
    ForEachActiveSlot(env, [&](int s, int, int k) {
      const BeliefSummary b = SummarizeBelief(env.spec(), k, env.weights(s), env.weight_sum(s));
      const auto& access = env.spec().access[k];
      const int pick = access[streams_.at(s).Below(static_cast<uint32_t>(access.size()))];
      DecideThreshold(env, s, b, p_, actions, declarations, pick);
    });
  }

 private:
  std::string name_;
  double p_;
  EpisodeStreams streams_;
};

class FusionPolicy : public TeamPolicy {
 public:
  // `coded`: fusion-code:P, fusion over a code in learned symbols; with `compact`,
  // fusion-code-compact:P (evaluation/policy.h).
  FusionPolicy(std::string name, double p, const EnvSpec& spec, bool coded = false, bool compact = false)
      : name_(std::move(name)),
        p_(p),
        log_confusion_(DeclarationLogConfusion(spec, p)),
        coded_(coded),
        compact_(compact) {
    if (!coded_) return;
    if (compact_) {
      SetCompactCode(spec);
      return;
    }
    // Q bits of each sample take 2^Q M report symbols, then M declarations (+1 "not mine") and
    // "nothing yet": the most Q, up to QUANTIZED_EVIDENCE's, whose code the alphabet holds.
    const int m = spec.num_processes, not_mine = spec.declaration == NOT_MINE ? 1 : 0;
    const auto needed = [&](int bits) { return ((1 << bits) + 1) * m + not_mine + 1; };
    if (spec.messages != LEARNED_SYMBOLS || spec.learned_symbols() < needed(1)) {
      throw PolicySpecError("policy '" + name_ + "': the code needs messages: LEARNED_SYMBOLS with at least " +
                            std::to_string(needed(1)) + " symbols (3M + 1" +
                            (not_mine ? std::string(" + 1 for \"not mine\"") : "") + "), not " + spec.Describe());
    }
    int bits = 1;
    while (bits < kMaxEvidenceBits && needed(bits + 1) <= spec.learned_symbols()) ++bits;
    code_bins_ = spec;
    SetEvidenceBins(code_bins_, bits);
    code_reports_end_ = (1 << bits) * m;
    code_declarations_end_ = needed(bits) - 1;
  }
  std::string name() const override { return name_; }
  void Act(const VecEnv& env, std::span<int32_t> actions, std::span<int32_t> declarations) override {
    if (coded_ && env.symbol_phase()) {  // fusion-code reports the sample of this round
      ForEachActiveSlot(env, [&](int s, int, int) { actions[s] = ReportAction(env, s); });
      return;
    }
    if (SendSymbolZero(env, actions)) return;
    const int k_agents = env.num_agents(), m = env.num_processes();
    const size_t slots = static_cast<size_t>(env.num_envs()) * k_agents;
    if (folded_.size() != slots * k_agents) {
      folded_.assign(slots * k_agents, 0);
      last_report_.assign(slots * k_agents, -1);
      offset_.assign(slots * m, 0.0);
      has_offset_.assign(slots, 0);
      episode_.assign(env.num_envs(), -1);
      scratch_.assign(m, 0.0);
    }
    ForEachLiveEnv(env, [&](int e) {
      if (episode_[e] == env.episode_index(e)) return;
      episode_[e] = env.episode_index(e);  // a new episode: forget the last one's declarations
      for (int k = 0; k < k_agents; ++k) {
        const int s = e * k_agents + k;
        has_offset_[s] = 0;
        std::fill_n(&folded_[static_cast<size_t>(s) * k_agents], k_agents, 0);
        std::fill_n(&last_report_[static_cast<size_t>(s) * k_agents], k_agents, -1);
        std::fill_n(&offset_[static_cast<size_t>(s) * m], m, 0.0);
      }
    });
    ForEachActiveSlot(env, [&](int s, int e, int k) {
      FoldReceived(env, e, k);
      if (!has_offset_[s]) {
        DecideThreshold(env, s, SummarizeBelief(env.spec(), k, env.weights(s), env.weight_sum(s)), p_, actions,
                        declarations);
        return;
      }
      const double* l = env.log_likelihood(s);
      const double* off = &offset_[static_cast<size_t>(s) * m];
      double top = -INFINITY;
      for (int i = 0; i < m; ++i) top = std::max(top, l[i] + off[i]);
      double sum = 0.0;
      for (int i = 0; i < m; ++i) sum += scratch_[i] = std::exp(l[i] + off[i] - top);
      DecideThreshold(env, s, SummarizeBelief(env.spec(), k, scratch_.data(), sum), p_, actions, declarations);
    });
    if (coded_)
      ForEachActiveSlot(env, [&](int s, int, int) { actions[s] = CodedAction(env, s, actions, declarations); });
  }

 private:
  // fusion-code: the symbol sent with the action decided: a sampling agent reports its last
  // sample (bin b of process i: b M + i, or "nothing yet", the last symbol); a stopping one its
  // declaration d (2^Q M + d, d = M for "not mine").
  // fusion-code in the symbol phase: the report of the sample just taken, with base action 0.
  int32_t ReportAction(const VecEnv& env, int s) const {
    const int m = env.num_processes();
    return (code_bins_.EvidenceBin(env.last_observation(s)) * m + env.last_sampled(s)) * env.spec().base_actions();
  }

  // fusion-code-compact: after the sample every report is of its own round (no "nothing yet"),
  // and a stopping agent nearly always declares the process it sampled last, so two stop
  // symbols ("the process I reported last", "another": heard as no declaration) leave the rest
  // of the alphabet to L levels of each sample, L = (symbols - 2) / M, up to 2^4.
  void SetCompactCode(const EnvSpec& spec) {
    const int m = spec.num_processes;
    const int levels =
        spec.messages == LEARNED_SYMBOLS ? std::min(1 << kMaxEvidenceBits, (spec.learned_symbols() - 2) / m) : 0;
    if (!spec.symbols_after_sample || levels < 2) {
      throw PolicySpecError("policy '" + name_ +
                            "': the compact code needs messages: LEARNED_SYMBOLS with symbols_after_sample and at "
                            "least 2M + 2 = " +
                            std::to_string(2 * m + 2) + " symbols, not " + spec.Describe());
    }
    code_bins_ = spec;
    SetEvidenceLevels(code_bins_, levels);
    code_reports_end_ = levels * m;
    code_declarations_end_ = code_reports_end_ + 2;
  }

  int32_t CodedAction(const VecEnv& env, int s, std::span<const int32_t> actions,
                      std::span<const int32_t> declarations) const {
    const EnvSpec& spec = env.spec();
    const int m = spec.num_processes;
    const int32_t a = actions[s];
    int32_t symbol = spec.learned_symbols() - 1;
    if (a < m) {
      if (const int last = env.last_sampled(s); last >= 0) {
        symbol = code_bins_.EvidenceBin(env.last_observation(s)) * m + last;
      }
    } else {
      // DecideThreshold names the declaration: M + d under LEARNED, else in `declarations`.
      const int32_t d = spec.declaration == LEARNED ? a - m : declarations[s];
      if (compact_) {
        symbol = code_reports_end_ + (d == env.last_sampled(s) ? 0 : 1);
      } else {
        symbol = code_reports_end_ + (d == kNotMine ? m : d);
      }
    }
    return symbol * spec.base_actions() + a;
  }

  // Folds what agent k of env e received this round into its offset: a declaration once (it is
  // resent every round, so one lost on the channel is folded in at the first round it gets
  // through), and under QUANTIZED_EVIDENCE each sample's bin, exactly.
  void FoldReceived(const VecEnv& env, int e, int k) {
    const EnvSpec& spec = env.spec();
    const int k_agents = env.num_agents(), m = env.num_processes();
    const int s = e * k_agents + k;
    if (spec.messages == NONE) return;
    for (int j = 0; j < k_agents; ++j) {
      if (j == k || folded_[static_cast<size_t>(s) * k_agents + j]) continue;
      const int32_t symbol = env.received_symbol(s, j);
      if (coded_) {
        FoldCoded(s, j, symbol, m, k_agents);
        continue;
      }
      if (const int process = spec.SymbolProcess(symbol); process >= 0) {
        if (spec.messages != QUANTIZED_EVIDENCE) continue;
        offset_[static_cast<size_t>(s) * m + process] += spec.evidence_bin_llr[spec.SymbolBin(symbol)];
        has_offset_[s] = 1;
        continue;
      }
      const int d = spec.SymbolDeclarationIndex(symbol);  // 0..M-1 a process, M "not mine"
      if (d < 0) continue;                                // nothing received this round
      const double* lc = &log_confusion_[(static_cast<size_t>(j) * (m + 1) + d) * m];
      double* off = &offset_[static_cast<size_t>(s) * m];
      for (int h = 0; h < m; ++h) off[h] += lc[h];
      folded_[static_cast<size_t>(s) * k_agents + j] = 1;
      has_offset_[s] = 1;
    }
  }

  // fusion-code: a report b M + i adds bin b's ratio to process i (each round's once); a
  // declaration 2^Q M + d is folded in once, as fusion's.
  void FoldCoded(int s, int j, int32_t symbol, int m, int k_agents) {
    int& last_report = last_report_[static_cast<size_t>(s) * k_agents + j];
    if (symbol < 0) {
      last_report = -1;  // a round lost: what j reported last is no longer known
      return;
    }
    if (symbol < code_reports_end_) {
      offset_[static_cast<size_t>(s) * m + symbol % m] += code_bins_.evidence_bin_llr[symbol / m];
      has_offset_[s] = 1;
      last_report = symbol % m;
      return;
    }
    if (symbol >= code_declarations_end_) return;  // "nothing yet"
    int d = symbol - code_reports_end_;
    if (compact_) {
      // Folded once: "the process I reported last" as that declaration, when it is known.
      folded_[static_cast<size_t>(s) * k_agents + j] = 1;
      if (d != 0 || last_report < 0) return;
      d = last_report;
    }
    const double* lc = &log_confusion_[(static_cast<size_t>(j) * (m + 1) + d) * m];
    double* off = &offset_[static_cast<size_t>(s) * m];
    for (int h = 0; h < m; ++h) off[h] += lc[h];
    folded_[static_cast<size_t>(s) * k_agents + j] = 1;
    has_offset_[s] = 1;
  }

  std::string name_;
  double p_;
  std::vector<double> log_confusion_;
  std::vector<uint8_t> folded_, has_offset_;
  std::vector<double> offset_, scratch_;
  std::vector<int64_t> episode_;
  std::vector<int> last_report_;  // fusion-code: per slot and peer, the process of its last report heard, or -1
  bool coded_ = false;
  bool compact_ = false;           // fusion-code-compact (SetCompactCode)
  EnvSpec code_bins_;              // fusion-code: the scenario with QUANTIZED_EVIDENCE's bins of Q bits
  int code_reports_end_ = 0;       // fusion-code: symbols below it are reports (2^Q M)
  int code_declarations_end_ = 0;  // fusion-code: symbols from code_reports_end_ up to it are declarations
};

class PooledPolicy : public TeamPolicy {
 public:
  PooledPolicy(std::string name, double p, const EnvSpec& spec) : name_(std::move(name)), p_(p) {
    for (double q : spec.prior) log_prior_.push_back(std::log(q));
    shared_.assign(spec.num_processes, 0.0);
    weights_.assign(spec.num_processes, 0.0);
  }
  std::string name() const override { return name_; }
  bool decentralized() const override { return false; }
  void Act(const VecEnv& env, std::span<int32_t> actions, std::span<int32_t> declarations) override {
    if (SendSymbolZero(env, actions)) return;
    const int k_agents = env.num_agents(), m = env.num_processes();
    ForEachLiveEnv(env, [&](int e) {
      // Observations are independent given the anomaly, so the pooled log posterior is the sum
      // of the agents' log-likelihoods with the prior counted once.
      for (int i = 0; i < m; ++i) shared_[i] = -(k_agents - 1) * log_prior_[i];
      for (int k = 0; k < k_agents; ++k) {
        const double* l = env.log_likelihood(e * k_agents + k);
        for (int i = 0; i < m; ++i) shared_[i] += l[i];
      }
      const double top = *std::max_element(shared_.begin(), shared_.end());
      double sum = 0.0;
      for (int i = 0; i < m; ++i) sum += weights_[i] = std::exp(shared_[i] - top);
      const double shared_max = 1.0 / sum;  // the largest weight is exp(0) = 1
      bool any_at_horizon = false;
      for (int k = 0; k < k_agents; ++k) {
        const int s = e * k_agents + k;
        any_at_horizon |= env.active(s) && !env.can_sample_more(s);
      }
      for (int k = 0; k < k_agents; ++k) {
        const int s = e * k_agents + k;
        if (!env.active(s)) continue;
        BeliefSummary b = SummarizeBelief(env.spec(), k, weights_.data(), sum);
        // All stop together: on the shared maximum, whatever this agent may declare.
        if (shared_max >= p_ || any_at_horizon)
          b.top_probability = 1.0;
        else
          b.top_probability = 0.0;
        DecideThreshold(env, s, b, p_, actions, declarations);
      }
    });
  }

 private:
  std::string name_;
  double p_;
  std::vector<double> log_prior_, shared_, weights_;
};

}  // namespace

std::unique_ptr<TeamPolicy> MakeClassicalPolicy(const std::string& text, const EnvSpec& spec, uint64_t seed) {
  const auto colon = text.find(':');
  const std::string kind = text.substr(0, colon);
  if (kind == "aif" || kind == "aif-echo") return MakeAifPolicy(text, spec);
  if (kind != "threshold" && kind != "random" && kind != "fusion" && kind != "fusion-code" &&
      kind != "fusion-code-compact" && kind != "pooled" && kind != "pooled-code")
    return nullptr;
  if (colon == std::string::npos || colon + 1 >= text.size()) {
    throw PolicySpecError("policy '" + text + "': expected " + kind + ":P with P in (0, 1), e.g. " + kind + ":0.99");
  }
  const std::string p_text = text.substr(colon + 1);
  char* end = nullptr;
  const double p = std::strtod(p_text.c_str(), &end);
  if (end == p_text.c_str() || *end != '\0' || !std::isfinite(p) || p <= 0.0 || p >= 1.0) {
    throw PolicySpecError("policy '" + text + "': threshold P = '" + p_text + "' must be a number in (0, 1)");
  }
  if (kind == "threshold") return std::make_unique<ThresholdPolicy>(text, p);
  if (kind == "random") return std::make_unique<RandomPolicy>(text, p, seed);
  if (kind == "fusion" || kind == "fusion-code" || kind == "fusion-code-compact") {
    return std::make_unique<FusionPolicy>(text, p, spec, kind != "fusion", kind == "fusion-code-compact");
  }
  if (kind == "pooled-code") return MakePooledCodePolicy(text, p, spec);
  return std::make_unique<PooledPolicy>(text, p, spec);
}

}  // namespace marla
