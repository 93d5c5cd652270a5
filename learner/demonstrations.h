// Demonstrations: what a classical team policy does, as the actor would see it, for a warm
// start of the learned actor by behaviour cloning (ppo.warm_start). Each row is one acting
// agent's step: its own observation (decentralized: posterior + received messages), its legal
// actions, and the action the teacher took in the actor's encoding (under LEARNED a stop
// carries the teacher's declaration, M + d).
#ifndef MARLA_LEARNER_DEMONSTRATIONS_H_
#define MARLA_LEARNER_DEMONSTRATIONS_H_

#include <cstdint>
#include <vector>

#include "env/env_spec.h"
#include "evaluation/policy.h"

namespace marla {

struct Demonstrations {
  int observation_size = 0, num_actions = 0;
  std::vector<float> observation;  // rows x observation_size
  std::vector<uint8_t> legal;      // rows x num_actions
  std::vector<int32_t> action;     // rows
  int64_t rows() const { return static_cast<int64_t>(action.size()); }
};

// Plays `teacher` on `num_envs` environments (streams from `seed`) until at least `min_rows`
// agent-steps are recorded and the episodes in flight have finished.
Demonstrations CollectDemonstrations(const EnvSpec& spec, TeamPolicy& teacher, int num_envs, uint64_t seed,
                                     int64_t min_rows);

}  // namespace marla

#endif  // MARLA_LEARNER_DEMONSTRATIONS_H_
