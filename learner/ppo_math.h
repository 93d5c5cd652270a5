// The parts of PPO that need no tensors: advantages, the KL-coefficient rule, the lr schedule.
#ifndef MARLA_LEARNER_PPO_MATH_H_
#define MARLA_LEARNER_PPO_MATH_H_

#include <cstdint>
#include <span>
#include <vector>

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

// Learning rate in force after `agent_steps` (piecewise constant schedule, else ppo.lr).
double ScheduledLr(const PpoConfig& ppo, uint64_t agent_steps);

}  // namespace marla

#endif  // MARLA_LEARNER_PPO_MATH_H_
