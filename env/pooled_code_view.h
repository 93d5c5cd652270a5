// The common view of the pooled code: what pooled-code:P (policies/pooled_code_policy.h) acts
// on, and what env.pooled_code_view shows an actor. One class for both, so that the rule and a
// team copying it keep the same view to the last bit.
//
// Per slot (an agent of an episode): M log weights, the prior plus every level heard so far,
// each added at the process its sender samples by this same view; and that process for every
// agent of the team (its accessible process with the largest weight, lowest id first). On a
// channel that delivers every symbol the next round all agents of an episode hold one view, and
// so each knows what every peer samples without being told. A level is one of
// EnvSpec::pooled_code_levels() bins of equal mass under N(mu / 2, sigma^2).
#ifndef MARLA_ENV_POOLED_CODE_VIEW_H_
#define MARLA_ENV_POOLED_CODE_VIEW_H_

#include <cstdint>
#include <vector>

#include "env/env_spec.h"

namespace marla {

class PooledCodeViews {
 public:
  PooledCodeViews() = default;
  // Views for `slots` slots of the scenario, each of them before Start.
  PooledCodeViews(const EnvSpec& spec, int slots);

  bool empty() const { return views_.empty(); }
  int levels() const { return static_cast<int>(code_.evidence_bin_llr.size()); }
  // The level an observed sample value is sent as.
  int Level(double value) const { return code_.EvidenceBin(value); }

  // Slot s's view before any symbol: the prior, and every agent's pick by it.
  void Start(int s);
  // Adds agent j's level at the process j samples by slot s's view. A symbol that is no level
  // (negative: nothing heard) adds nothing. Call for every agent of a round in the same order
  // (0..K-1) in every slot, then Pick: views that agree stay equal to the last bit.
  void Add(int s, int j, int32_t symbol);
  // After a round's Adds: every agent's pick by slot s's view now.
  void Pick(int s);

  const double* view(int s) const { return &views_[static_cast<size_t>(s) * m_]; }
  int pick(int s, int j) const { return picks_[static_cast<size_t>(s) * k_ + j]; }
  // Slot s's view as weights exp(view - max) into `weights` (M of them); returns their sum,
  // so 1 / sum is the share of the largest (SummarizeBelief reads them as a belief).
  double Weights(int s, double* weights) const;

 private:
  EnvSpec code_;  // the scenario with the levels' bins
  int m_ = 0, k_ = 0;
  std::vector<double> log_prior_;
  std::vector<double> views_;  // per slot, M log weights
  std::vector<int> picks_;     // per slot and agent: the process it samples by the slot's view
  std::vector<double> scratch_;
};

}  // namespace marla

#endif  // MARLA_ENV_POOLED_CODE_VIEW_H_
