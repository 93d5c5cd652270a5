// CheckTrajectoryData: what a TrajectoryData from a worker must pass before the learner uses
// it. The learner's batch verifier (batch_check/batch_verifier.h) calls it; the fuzzer links it
// without LibTorch.
//
// Nothing received is trusted: CheckTrajectoryData refuses anything the learner could not train
// on, or that a worker running the granted policy on the spec's simulator could not have
// produced, with a reason (counted by the learner) and a detail that names the field and value,
// so a bad message is counted and dropped, never trained on and never a crash. What it checks:
//  - shapes against the spec, finite values, actions in range and legal;
//  - structure: agent trajectories come K at a time (agents 0 .. K-1, one episode), every step
//    but the last samples a process and the last stops, at most horizon + 1 steps, and each
//    step's legal mask is exactly the one the env writes for that agent at that step;
//  - observations and states: posteriors in [0, 1] summing to 1, message one-hots and flags in
//    {0, 1} with at most one process set, count features in [0, 1]; an agent's block of the
//    critic's state equals its observation, the other blocks are valid observations or zeros;
//  - rewards: after removing the shaping terms (recomputed from the observations), a sampling
//    step pays -c n for n = 1 .. K agents sampling, a last step lies in StepRewardBounds, and
//    every agent of an episode sums to the same Bayes risk, whose terminal part is one of J(w);
//  - log-probabilities: in [kMinLogProb, 0]; with a behaviour actor, equal to what that actor
//    gives the action (within kLogProbTolerance);
//  - episode sums: episodes, samples and Bayes risk recomputed from the steps and compared,
//    wrong declarations within what the terminal costs allow;
//  - the anomaly each step carries for the critic: one process per episode, and (except under
//    NOT_MINE) one that makes the declarations as wrong as the terminal cost says;
//  - size: at most `max_steps` steps (the grant plus the episodes in flight).
// What it cannot check: that the observation values came from real samples (a worker may
// invent a consistent episode); that is what the log-probability check bounds: such data must
// still have been acted on by the granted policy.
#ifndef MARLA_BATCH_CHECK_TRAJECTORY_CHECK_H_
#define MARLA_BATCH_CHECK_TRAJECTORY_CHECK_H_

#include <cstdint>
#include <optional>
#include <string>

#include "env/env_spec.h"
#include "marla/wire.pb.h"
#include "wire/wire.h"

namespace marla {

class ActorNetwork;

// The lowest behaviour log-probability accepted: the chance that a sampled action had
// probability below e^-40 is at most (actions) e^-40 ~ 1e-16 per step, so an honest worker never
// sends one in any run, while the PPO ratio exp(new - old) stays finite in float.
inline constexpr float kMinLogProb = -40.0f;
// Recomputed and reported log-probabilities may differ by this much (float logits; Eigen's
// products round differently for different batch sizes).
inline constexpr double kLogProbTolerance = 1e-3;

// What the learner knows about a batch beyond the spec.
struct BatchContext {
  uint64_t current_version = 0;  // a batch claiming a newer policy version is refused
  double reward_shaping = 0.0;   // ppo.reward_shaping: the workers add these terms
  int64_t max_steps = kMaxBatchSteps;
  // The actor of data.policy_version(): the behaviour log-probabilities are recomputed with it
  // (one forward pass). nullptr: only their range is checked.
  const ActorNetwork* behaviour = nullptr;
};

struct BatchRefusal {
  std::string reason;  // a counter name: invalid_batch, oversized, observation_out_of_range, ...
  std::string detail;  // "field: problem", naming the step and value
};

// nullopt when `data` is a batch the learner can train on for `spec`; otherwise why not, with
// the field and value (BatchRefusal.detail).
std::optional<BatchRefusal> CheckTrajectoryData(const TrajectoryData& data, const EnvSpec& spec,
                                                const BatchContext& context);

// The behaviour log-probabilities of a batch that passed CheckTrajectoryData, recomputed with
// the actor of its policy version (one forward pass): refused as not_behaviour_policy when one
// differs by more than kLogProbTolerance. With `audit_fraction` < 1 only that fraction of the
// steps is recomputed (at least one), drawn from `audit_seed`, which the sender must not know.
// CheckTrajectoryData calls it, on every step, when given the actor.
std::optional<BatchRefusal> CheckBehaviourLogProbs(const TrajectoryData& data, const ActorNetwork& behaviour,
                                                   double audit_fraction = 1.0, uint64_t audit_seed = 0);

// The range of one step's reward before shaping: a sampling step pays between -c K and -c; the
// last step of an agent (it stopped) carries its peers' later sampling costs and the terminal
// cost, so at least -(c (K - 1) horizon + max J + K horizon_penalty) and at most 0. Shaping
// adds at most reward_shaping in either direction.
struct RewardBounds {
  double lowest, highest;
};
RewardBounds StepRewardBounds(const EnvSpec& spec, double reward_shaping);

}  // namespace marla

#endif  // MARLA_BATCH_CHECK_TRAJECTORY_CHECK_H_
