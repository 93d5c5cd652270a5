// The terminal cost the learner trains on (ppo.expected_terminal_cost): each episode's realised
// J(wrong) replaced by its expectation given every sample the team took.
//
// Why it is the same objective: the agents' actions depend on the anomaly only through their
// samples, so E[J(wrong) | all samples, all declarations] has the same mean as J(wrong) under
// every policy. It is a Rao-Blackwellisation of the return: the rare wrong declaration, which
// dominates the return's variance at small sampling costs, is paid as its probability instead
// of all or nothing. The team's posterior given all samples is the product of the agents' final
// posteriors over the prior^(K-1) (their samples are independent given the anomaly).
//
// Contract
// - `batch` is laid out as RolloutCollector writes it and batch_check/trajectory_check.h checks it: episodes of
//   K agent trajectories, agents 0 .. K-1 in order, each ending with its stop step, whose
//   observation starts with the agent's final normalised posterior; batch.anomaly is filled.
// - reward (batch.reward's values, or a copy being changed) gets, at the last step of every
//   agent of an episode, J(wrong for the true anomaly) - sum_i pi_i J(wrong if i were it).
//   Horizon penalties and sampling costs are untouched, so an agent's rewards still sum to one
//   value per episode, now c * samples + E[J] + horizon penalties.
// - An episode whose pooled posterior underflows everywhere (the agents' posteriors, as
//   floats, exclude each other's favourites) keeps its realised cost.
// - A batch that does not fit that layout throws std::invalid_argument naming what is wrong.
// Returns the number of episodes whose terminal cost was replaced.
#ifndef MARLA_LEARNER_EXPECTED_TERMINAL_COST_H_
#define MARLA_LEARNER_EXPECTED_TERMINAL_COST_H_

#include <cstdint>
#include <span>

#include "env/env_spec.h"
#include "wire/trajectory.h"

namespace marla {

int64_t ReplaceTerminalCostsByExpectation(const EnvSpec& spec, const TrajectoryBatch& batch, std::span<float> reward);

}  // namespace marla

#endif  // MARLA_LEARNER_EXPECTED_TERMINAL_COST_H_
