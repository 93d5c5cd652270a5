// Averages of actors: the weights of several actors of one shape, element by element
// (stochastic weight averaging of a run's late checkpoints, `marla average`). Late PPO updates
// move the actor by about as much as the gain left to find; docs/learning.md ("Past aif-echo's
// level") measures whether the mean of the last checkpoints plays better than the last one.
// The actors must come from one run: the mean of two unrelated networks is not a network of
// either's behaviour.
#ifndef MARLA_POLICIES_ACTOR_AVERAGE_H_
#define MARLA_POLICIES_ACTOR_AVERAGE_H_

#include <string>
#include <vector>

#include "marla/policy.pb.h"

namespace marla {

// The actor whose every weight and bias is the mean of the actors' own, with the first actor's
// shape and options and the largest policy_version. Each actor is checked as ActorNetwork::
// FromProto checks a received one, and every one must match the first in kind, sizes, layer
// shapes, activations and options; throws WeightsError (policies/actor.h) naming the actor
// (its index) and what differs. Throws std::invalid_argument for no actors.
ActorWeights AverageActorWeights(const std::vector<ActorWeights>& actors);

// A checkpoint and what to call it in messages (its path).
struct NamedCheckpoint {
  std::string name;
  Checkpoint checkpoint;
};

// The checkpoint that plays the mean actor of `checkpoints`: the config, observation model and
// counters (updates, agent-steps, episodes, policy version) of the one with the most updates,
// and no LibTorch state (actor_module, critic_module, optimizer), so it cannot be resumed.
// Every checkpoint must hold the same scenario (config.env) and observation model as that one;
// throws WeightsError naming the two that differ, or what AverageActorWeights throws, with the
// checkpoint's name in place of its index.
Checkpoint AverageCheckpoints(const std::vector<NamedCheckpoint>& checkpoints);

}  // namespace marla

#endif  // MARLA_POLICIES_ACTOR_AVERAGE_H_
