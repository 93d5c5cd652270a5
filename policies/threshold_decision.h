// Pieces the classical policies share (policies/classical_policies.cc, policies/aif_policy.cc):
// the threshold decision on a belief, and the confusion model by which fusion and aif fold in a
// peer's declaration. Internal to policies/.
#ifndef MARLA_POLICIES_THRESHOLD_DECISION_H_
#define MARLA_POLICIES_THRESHOLD_DECISION_H_

#include <cmath>
#include <span>
#include <vector>

#include "env/env_spec.h"
#include "env/vec_env.h"

namespace marla {

// Writes the decision "threshold at P on this belief" for slot s: stop and declare the belief's
// declaration once its top probability reaches p (or the agent can sample no more), else
// sample `sample_instead` when given, else the belief's best accessible process.
inline void DecideThreshold(const VecEnv& env, int s, const BeliefSummary& b, double p, std::span<int32_t> actions,
                            std::span<int32_t> declarations, int sample_instead = -1) {
  const EnvSpec& spec = env.spec();
  const int m = spec.num_processes;
  if (b.top_probability >= p || !env.can_sample_more(s) || b.best_accessible < 0) {
    if (spec.declaration == LEARNED) {
      actions[s] = m + (b.declaration < 0 ? 0 : b.declaration);
      declarations[s] = kRuleDeclaration;
    } else {
      actions[s] = spec.stop_action();
      declarations[s] = b.declaration;
    }
    return;
  }
  actions[s] = sample_instead >= 0 ? sample_instead : b.best_accessible;
  declarations[s] = kRuleDeclaration;
}

// log P(peer j declares d | anomaly h), for d a process or kNotMine (index M), indexed
// [(j * (M + 1) + d) * M + h]: P if d is what h makes j declare, (1 - P) / (|D| - 1) otherwise.
inline std::vector<double> DeclarationLogConfusion(const EnvSpec& spec, double p) {
  const int m = spec.num_processes, k_agents = spec.num_agents;
  std::vector<double> out(static_cast<size_t>(k_agents) * (m + 1) * m, 0.0);
  for (int j = 0; j < k_agents; ++j) {
    const bool coarse = spec.declaration == NOT_MINE && static_cast<int>(spec.access[j].size()) < m;
    const int declarable = coarse ? static_cast<int>(spec.access[j].size()) + 1 : m;
    const double wrong = declarable > 1 ? (1.0 - p) / (declarable - 1) : 1e-300;
    for (int d = 0; d <= m; ++d) {
      for (int h = 0; h < m; ++h) {
        const int truth = coarse && !spec.can_sample(j, h) ? m : h;
        out[(static_cast<size_t>(j) * (m + 1) + d) * m + h] = std::log(d == truth ? p : wrong);
      }
    }
  }
  return out;
}

}  // namespace marla

#endif  // MARLA_POLICIES_THRESHOLD_DECISION_H_
