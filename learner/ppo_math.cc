#include "learner/ppo_math.h"

#include <algorithm>
#include <stdexcept>

namespace marla {

void ComputeGae(std::span<const float> reward, std::span<const float> value, std::span<const uint8_t> last,
                double gamma, double lambda, std::vector<float>& advantages, std::vector<float>& returns) {
  const size_t n = reward.size();
  if (value.size() != n || last.size() != n) throw std::invalid_argument("ComputeGae: length mismatch");
  if (n > 0 && !last[n - 1]) throw std::invalid_argument("ComputeGae: the last step must end a trajectory");
  advantages.assign(n, 0.0f);
  returns.assign(n, 0.0f);
  double next_adv = 0.0, next_value = 0.0;
  for (size_t i = n; i-- > 0;) {
    if (last[i]) next_adv = 0.0, next_value = 0.0;
    const double delta = reward[i] + gamma * next_value - value[i];
    next_adv = delta + gamma * lambda * next_adv;
    next_value = value[i];
    advantages[i] = static_cast<float>(next_adv);
    returns[i] = static_cast<float>(next_adv + value[i]);
  }
}

double AdaptKlCoeff(double beta, double kl, const PpoConfig& ppo) {
  if (kl > ppo.kl_band() * ppo.kl_target()) return beta * ppo.kl_increase();
  if (kl < ppo.kl_target() / ppo.kl_band()) return beta * ppo.kl_decrease();
  return beta;
}

double ScheduledLr(const PpoConfig& ppo, uint64_t agent_steps) {
  double lr = ppo.lr();
  if (ppo.lr_schedule_size() > 0) {
    for (const auto& point : ppo.lr_schedule()) {
      if (agent_steps >= point.agent_steps()) lr = point.lr();
    }
    return lr;
  }
  const double total = static_cast<double>(ppo.total_agent_steps());
  const double start = ppo.lr_decay_from() * total;
  if (ppo.lr_decay_from() >= 1.0 || static_cast<double>(agent_steps) <= start) return lr;
  const double progress = std::min(1.0, (static_cast<double>(agent_steps) - start) / (total - start));
  return lr * (1.0 - progress * (1.0 - ppo.lr_final_fraction()));
}

double StopAtOnceRisk(const EnvSpec& spec) {
  const double p =
      spec.prior.empty() ? 1.0 / spec.num_processes : *std::max_element(spec.prior.begin(), spec.prior.end());
  return p * spec.terminal_cost.front() + (1.0 - p) * spec.terminal_cost.back();
}

bool TeamBeatsStoppingAtOnce(const PpoConfig& ppo, double stop_at_once_risk, std::span<const float> reward,
                             std::span<const uint8_t> last) {
  if (ppo.lr_drop_fraction() >= 1.0 || reward.size() != last.size()) return false;
  double returns = 0;
  int64_t trajectories = 0;
  for (size_t i = 0; i < reward.size(); ++i) {
    returns += reward[i];
    trajectories += last[i] != 0 ? 1 : 0;
  }
  if (trajectories == 0) return false;
  const double risk = -returns / static_cast<double>(trajectories);
  return risk < ppo.lr_drop_risk() * stop_at_once_risk;
}

PpoConfig WithStepBudget(PpoConfig ppo, std::optional<uint64_t> steps) {
  if (steps) ppo.set_total_agent_steps(*steps);
  return ppo;
}

}  // namespace marla
