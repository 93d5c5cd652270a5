// TrajectoryBatch: what rollouts hand the learner. Agent-steps are stored agent trajectory by
// agent trajectory (each contiguous, in time order, its last step flagged), so advantages can
// be computed with one backward pass. The team reward every agent receives is attributed as:
// each step's team reward goes to the agents that acted in it, and what accrues after an agent
// stopped (its peers' sampling costs, the terminal cost) is added to its last step. So the sum
// of an agent's rewards is minus its episode's team Bayes risk.
#ifndef MARLA_WIRE_TRAJECTORY_H_
#define MARLA_WIRE_TRAJECTORY_H_

#include <cstdint>
#include <vector>

namespace marla {

struct TrajectoryBatch {
  int observation_size = 0;
  int state_size = 0;  // global state: K observations, zeros for stopped agents
  int num_actions = 0;
  int num_agents = 0;
  uint64_t policy_version = 0;

  std::vector<float> observation;  // steps x observation_size
  std::vector<float> state;        // steps x state_size
  std::vector<uint8_t> legal;      // steps x num_actions
  std::vector<int32_t> action;     // steps
  std::vector<int32_t> agent;      // steps: agent index k (for the critic's one-hot)
  std::vector<float> log_prob;     // steps: behaviour log-probability of the action
  std::vector<float> reward;       // steps
  std::vector<uint8_t> last;       // steps: 1 at the last step of an agent trajectory
  std::vector<int32_t> anomaly;    // steps: the episode's anomaly, for the centralized critic only

  // Episodes in the batch and their outcomes.
  int64_t episodes = 0;
  double bayes_risk_sum = 0.0;
  double wrong_sum = 0.0;    // wrong declarations, summed over agents and episodes
  double samples_sum = 0.0;  // samples, summed over agents and episodes

  int64_t steps() const { return static_cast<int64_t>(action.size()); }

  // Appends `other` (same shapes); policy_version becomes the older of the two.
  void Append(const TrajectoryBatch& other) {
    if (action.empty()) {
      *this = other;
      return;
    }
    auto cat = [](auto& into, const auto& from) { into.insert(into.end(), from.begin(), from.end()); };
    cat(observation, other.observation);
    cat(state, other.state);
    cat(legal, other.legal);
    cat(action, other.action);
    cat(agent, other.agent);
    cat(log_prob, other.log_prob);
    cat(reward, other.reward);
    cat(last, other.last);
    cat(anomaly, other.anomaly);
    if (other.policy_version < policy_version) policy_version = other.policy_version;
    episodes += other.episodes;
    bayes_risk_sum += other.bayes_risk_sum;
    wrong_sum += other.wrong_sum;
    samples_sum += other.samples_sum;
  }
};

}  // namespace marla

#endif  // MARLA_WIRE_TRAJECTORY_H_
