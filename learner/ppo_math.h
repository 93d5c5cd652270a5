// The parts of PPO that need no tensors: advantages, the KL-coefficient rule, the lr schedule.
#ifndef MARLA_LEARNER_PPO_MATH_H_
#define MARLA_LEARNER_PPO_MATH_H_

#include <cstdint>
#include <optional>
#include <span>
#include <vector>

#include "env/env_spec.h"
#include "marla/config.pb.h"

namespace marla {

// Generalised advantage estimation over contiguous trajectories: last[t] = 1 ends a trajectory
// (the value after it is 0). advantages[t] = sum_l (gamma lambda)^l delta_{t+l},
// delta_t = r_t + gamma V_{t+1} - V_t; returns = advantages + values.
void ComputeGae(std::span<const float> reward, std::span<const float> value, std::span<const uint8_t> last,
                double gamma, double lambda, std::vector<float>& advantages, std::vector<float>& returns);

// The adaptive KL penalty: beta * increase when kl > band * target, beta * decrease when
// kl < target / band, else unchanged.
double AdaptKlCoeff(double beta, double kl, const PpoConfig& ppo);

// Learning rate in force after `agent_steps`: the piecewise constant ppo.lr_schedule if given,
// else ppo.lr until lr_decay_from * total_agent_steps and from there linearly down to
// lr * lr_final_fraction at total_agent_steps (and after it).
double ScheduledLr(const PpoConfig& ppo, uint64_t agent_steps);

// The Bayes risk of a team that declares before any sample: every agent names the most likely
// process of the prior, so all are right together with its probability p:
// p J(0) + (1 - p) J(K). (At M = 10 under the uniform prior and J = [0, 1, 2]: 1.8.)
double StopAtOnceRisk(const EnvSpec& spec);

// ppo.lr_drop_fraction's trigger: true when the agent trajectories of `reward` / `last` (as
// TrajectoryBatch's: 1 at the last step of each, whose rewards sum to minus its episode's
// Bayes risk) have a mean Bayes risk below ppo.lr_drop_risk * stop_at_once_risk. Always false
// with lr_drop_fraction 1 or no trajectory. The rewards are the batch's own training data,
// not the workers' reported risks.
bool TeamBeatsStoppingAtOnce(const PpoConfig& ppo, double stop_at_once_risk, std::span<const float> reward,
                             std::span<const uint8_t> last);

// `ppo` with total_agent_steps set to the run's budget (`steps` when given, as --steps), which
// is what ScheduledLr decays over; both training drivers pass their PpoConfig through it.
PpoConfig WithStepBudget(PpoConfig ppo, std::optional<uint64_t> steps);

}  // namespace marla

#endif  // MARLA_LEARNER_PPO_MATH_H_
