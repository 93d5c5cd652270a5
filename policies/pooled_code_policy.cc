#include "policies/pooled_code_policy.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "policies/threshold_decision.h"

namespace marla {
namespace {

class PooledCodePolicy : public TeamPolicy {
 public:
  PooledCodePolicy(std::string name, double p, const EnvSpec& spec) : name_(std::move(name)), p_(p), code_(spec) {
    levels_ = spec.pooled_code_levels();
    SetEvidenceLevels(code_, levels_);
    for (double q : spec.prior) log_prior_.push_back(std::log(q));
  }
  std::string name() const override { return name_; }

  void Act(const VecEnv& env, std::span<int32_t> actions, std::span<int32_t> declarations) override {
    const int base = env.spec().base_actions();
    if (env.symbol_phase()) {  // the level of the sample just taken, nothing else
      ForEachActiveSlot(env, [&](int s, int, int) { actions[s] = Level(env, s) * base; });
      return;
    }
    Resize(env);
    ForEachLiveEnv(env, [&](int e) {
      if (episode_[e] != env.episode_index(e)) StartEpisode(env, e);
    });
    ForEachActiveSlot(env, [&](int s, int, int k) {
      FoldLastRound(env, s, k);
      Decide(env, s, k, actions, declarations);
    });
  }

 private:
  int Level(const VecEnv& env, int s) const { return code_.EvidenceBin(env.last_observation(s)); }
  double* view(int s) { return &view_[static_cast<size_t>(s) * m_]; }
  int& pick(int s, int j) { return pick_[static_cast<size_t>(s) * k_agents_ + j]; }

  void Resize(const VecEnv& env) {
    k_agents_ = env.num_agents();
    m_ = env.num_processes();
    const size_t slots = static_cast<size_t>(env.num_envs()) * k_agents_;
    if (pick_.size() == slots * k_agents_) return;
    view_.assign(slots * m_, 0.0);
    pick_.assign(slots * k_agents_, -1);
    episode_.assign(env.num_envs(), -1);
    weights_.assign(m_, 0.0);
  }

  void StartEpisode(const VecEnv& env, int e) {
    episode_[e] = env.episode_index(e);
    for (int k = 0; k < k_agents_; ++k) {
      const int s = e * k_agents_ + k;
      std::copy(log_prior_.begin(), log_prior_.end(), view(s));
      for (int j = 0; j < k_agents_; ++j) pick(s, j) = -1;
    }
  }

  // Adds last round's levels to the view, each at the process its sender sampled by this
  // slot's view of that round (its own: the process it sampled). Agents in the same order in
  // every slot, so views that agree stay equal to the last bit.
  void FoldLastRound(const VecEnv& env, int s, int k) {
    double* v = view(s);
    for (int j = 0; j < k_agents_; ++j) {
      const int process = pick(s, j);
      if (process < 0) continue;
      pick(s, j) = -1;
      const int32_t symbol = j == k ? Level(env, s) : env.received_symbol(s, j);
      if (symbol < 0 || symbol >= levels_) continue;  // nothing heard from j this round
      v[process] += code_.evidence_bin_llr[symbol];
    }
  }

  // pooled:P on the common view, and what every agent does by that view this round.
  void Decide(const VecEnv& env, int s, int k, std::span<int32_t> actions, std::span<int32_t> declarations) {
    const double* v = view(s);
    const double top = *std::max_element(v, v + m_);
    double sum = 0.0;
    for (int i = 0; i < m_; ++i) sum += weights_[i] = std::exp(v[i] - top);
    const bool stop = 1.0 / sum >= p_;  // the largest weight is exp(0) = 1
    BeliefSummary b = SummarizeBelief(env.spec(), k, weights_.data(), sum);
    b.top_probability = stop ? 1.0 : 0.0;
    DecideThreshold(env, s, b, p_, actions, declarations);
    const int32_t base_action = actions[s];
    // The symbol with the action: the level of its last sample, as it sent in the symbol phase
    // (a sample's is ignored, a stop's is resent): one symbol for one observation, whichever
    // phase, which is what a team that copies the rule can learn.
    if (env.last_sampled(s) >= 0) actions[s] += Level(env, s) * env.spec().base_actions();
    for (int j = 0; j < k_agents_; ++j) {
      if (j == k) {
        pick(s, j) = base_action < m_ ? base_action : -1;
      } else if (!stop) {
        pick(s, j) = SummarizeBelief(env.spec(), j, weights_.data(), sum).best_accessible;
      }
    }
  }

  std::string name_;
  double p_;
  EnvSpec code_;  // the scenario with the levels' bins
  int levels_ = 0;
  int k_agents_ = 0, m_ = 0;
  std::vector<double> log_prior_, weights_;
  std::vector<double> view_;      // per slot, M log weights of its common view
  std::vector<int> pick_;         // per slot and agent j: the process j samples this round by the slot's view, or -1
  std::vector<int64_t> episode_;  // per env, the episode the views are of
};

}  // namespace

std::unique_ptr<TeamPolicy> MakePooledCodePolicy(const std::string& name, double p, const EnvSpec& spec) {
  if (spec.messages != LEARNED_SYMBOLS || !spec.symbols_after_sample) {
    throw PolicySpecError("policy '" + name +
                          "': the pooled code needs messages: LEARNED_SYMBOLS with symbols_after_sample (each level "
                          "is sent after its sample), not " +
                          spec.Describe());
  }
  if (spec.imperfect_channel()) {
    throw PolicySpecError("policy '" + name +
                          "': the pooled code needs a channel without loss or delay (the agents' common view "
                          "parts at the first lost or late message), not " +
                          spec.Describe());
  }
  return std::make_unique<PooledCodePolicy>(name, p, spec);
}

}  // namespace marla
