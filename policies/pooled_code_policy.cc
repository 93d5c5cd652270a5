#include "policies/pooled_code_policy.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "env/pooled_code_view.h"
#include "policies/threshold_decision.h"

namespace marla {
namespace {

class PooledCodePolicy : public TeamPolicy {
 public:
  PooledCodePolicy(std::string name, double p) : name_(std::move(name)), p_(p) {}
  std::string name() const override { return name_; }

  void Act(const VecEnv& env, std::span<int32_t> actions, std::span<int32_t> declarations) override {
    Resize(env);
    const int base = env.spec().base_actions();
    if (env.symbol_phase()) {  // the level of the sample just taken, nothing else
      ForEachActiveSlot(env, [&](int s, int, int) { actions[s] = Level(env, s) * base; });
      return;
    }
    ForEachLiveEnv(env, [&](int e) {
      if (episode_[e] != env.episode_index(e)) StartEpisode(env, e);
    });
    ForEachActiveSlot(env, [&](int s, int, int k) {
      FoldLastRound(env, s, k);
      Decide(env, s, k, actions, declarations);
    });
  }

 private:
  int Level(const VecEnv& env, int s) const { return views_.Level(env.last_observation(s)); }

  void Resize(const VecEnv& env) {
    const int slots = env.num_envs() * env.num_agents();
    if (static_cast<int>(sampled_.size()) == slots) return;
    views_ = PooledCodeViews(env.spec(), slots);
    sampled_.assign(slots, 0);
    episode_.assign(env.num_envs(), -1);
    weights_.assign(env.num_processes(), 0.0);
  }

  void StartEpisode(const VecEnv& env, int e) {
    episode_[e] = env.episode_index(e);
    for (int k = 0; k < env.num_agents(); ++k) {
      views_.Start(e * env.num_agents() + k);
      sampled_[e * env.num_agents() + k] = 0;
    }
  }

  // Adds last round's levels, its own and what it heard, to the slot's view, as
  // env.pooled_code_view does.
  void FoldLastRound(const VecEnv& env, int s, int k) {
    if (!sampled_[s]) return;  // the episode's first round: nothing sent yet
    sampled_[s] = 0;
    for (int j = 0; j < env.num_agents(); ++j) views_.Add(s, j, j == k ? Level(env, s) : env.received_symbol(s, j));
    views_.Pick(s);
  }

  // pooled:P on the common view.
  void Decide(const VecEnv& env, int s, int k, std::span<int32_t> actions, std::span<int32_t> declarations) {
    const double sum = views_.Weights(s, weights_.data());
    const bool stop = 1.0 / sum >= p_;  // the largest weight is exp(0) = 1
    BeliefSummary b = SummarizeBelief(env.spec(), k, weights_.data(), sum);
    b.top_probability = stop ? 1.0 : 0.0;
    DecideThreshold(env, s, b, p_, actions, declarations);
    if (actions[s] < env.num_processes()) sampled_[s] = 1;
    // The symbol with the action: the level of its last sample, as it sent in the symbol phase
    // (a sample's is ignored, a stop's is resent): one symbol for one observation, whichever
    // phase, which is what a team that copies the rule can learn.
    if (env.last_sampled(s) >= 0) actions[s] += Level(env, s) * env.spec().base_actions();
  }

  std::string name_;
  double p_;
  PooledCodeViews views_;
  std::vector<uint8_t> sampled_;  // per slot: it sampled last round, whose levels are still to be added
  std::vector<int64_t> episode_;  // per env, the episode the views are of
  std::vector<double> weights_;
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
  return std::make_unique<PooledCodePolicy>(name, p);
}

}  // namespace marla
