#include "learner/ppo_batch.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace marla {

void CheckBatchFitsScenario(const EnvSpec& spec, bool sees_anomaly, const TrajectoryBatch& batch) {
  const int64_t n = batch.steps();
  const int obs_size = spec.observation_size(), state_size = spec.global_state_size(), a_size = spec.num_actions();
  const int k_agents = spec.num_agents;
  if (n < 1) throw std::invalid_argument("PpoLearner::Update: empty batch");
  if (batch.observation_size != obs_size || batch.state_size != state_size || batch.num_actions != a_size ||
      static_cast<int64_t>(batch.observation.size()) != n * obs_size ||
      static_cast<int64_t>(batch.state.size()) != n * state_size ||
      static_cast<int64_t>(batch.legal.size()) != n * a_size || static_cast<int64_t>(batch.agent.size()) != n ||
      static_cast<int64_t>(batch.log_prob.size()) != n || static_cast<int64_t>(batch.reward.size()) != n ||
      static_cast<int64_t>(batch.last.size()) != n) {
    throw std::invalid_argument("PpoLearner::Update: batch shapes do not fit the scenario (observation_size " +
                                std::to_string(batch.observation_size) + ", want " + std::to_string(obs_size) +
                                "; state_size " + std::to_string(batch.state_size) + ", want " +
                                std::to_string(state_size) + "; num_actions " + std::to_string(batch.num_actions) +
                                ", want " + std::to_string(a_size) + "; " + std::to_string(n) + " steps with " +
                                std::to_string(batch.observation.size()) + " observation values)");
  }
  if (sees_anomaly && static_cast<int64_t>(batch.anomaly.size()) != n) {
    throw std::invalid_argument("PpoLearner::Update: the critic sees the anomaly, but the batch does not carry it");
  }
  // Every symbol may go with every base action: each symbol's block of a step's mask is symbol
  // 0's (what the learner's factored loss assumes).
  const int base_actions = spec.base_actions();
  for (int64_t i = 0; i < n && spec.learned_symbols() > 1; ++i) {
    const uint8_t* mask = &batch.legal[i * a_size];
    for (int symbol = 1; symbol < spec.learned_symbols(); ++symbol) {
      if (!std::equal(mask, mask + base_actions, mask + symbol * base_actions)) {
        throw std::invalid_argument("PpoLearner::Update: step " + std::to_string(i) + "'s legal actions with symbol " +
                                    std::to_string(symbol) + " are not those with symbol 0");
      }
    }
  }
  for (int64_t i = 0; i < n; ++i) {
    if (batch.action[i] < 0 || batch.action[i] >= a_size || !batch.legal[i * a_size + batch.action[i]] ||
        batch.agent[i] < 0 || batch.agent[i] >= k_agents ||
        (sees_anomaly && (batch.anomaly[i] < 0 || batch.anomaly[i] >= spec.num_processes))) {
      throw std::invalid_argument(
          "PpoLearner::Update: step " + std::to_string(i) + " has an illegal action, agent or anomaly (action " +
          std::to_string(batch.action[i]) + ", agent " + std::to_string(batch.agent[i]) +
          (sees_anomaly ? ", anomaly " + std::to_string(batch.anomaly[i]) : std::string()) + ")");
    }
  }
}

CriticInput MakeCriticInput(const EnvSpec& spec, const PpoConfig& ppo, const TrajectoryBatch& batch) {
  const int64_t n = batch.steps();
  const int obs_size = spec.observation_size(), state_size = spec.global_state_size();
  const int k_agents = spec.num_agents, m_processes = spec.num_processes;
  const bool sees_anomaly = ppo.critic_sees_anomaly();
  const int odds_at = state_size + k_agents + (sees_anomaly ? m_processes : 0);
  CriticInput in;
  in.width = odds_at + (ppo.critic_log_odds() ? k_agents * m_processes : 0);
  in.rows.assign(static_cast<size_t>(n) * in.width, 0.0f);
  for (int64_t i = 0; i < n; ++i) {
    float* row = &in.rows[i * in.width];
    std::copy_n(&batch.state[i * state_size], state_size, row);
    row[state_size + batch.agent[i]] = 1.0f;
    if (sees_anomaly) row[state_size + k_agents + batch.anomaly[i]] = 1.0f;
    if (!ppo.critic_log_odds()) continue;
    for (int k = 0; k < k_agents; ++k) {
      const float* posterior = row + k * obs_size;
      if (std::all_of(posterior, posterior + m_processes, [](float p) { return p == 0.0f; })) continue;  // stopped
      for (int j = 0; j < m_processes; ++j) {
        const double p = std::clamp(static_cast<double>(posterior[j]), 1e-30, 1.0);
        const double odds = std::log(p) - std::log(std::max(1.0 - p, 1e-30));
        row[odds_at + k * m_processes + j] = static_cast<float>(std::clamp(odds / 10.0, -2.0, 2.0));
      }
    }
  }
  return in;
}

std::vector<Minibatch> EpochMinibatches(int64_t n, int64_t mb, const std::vector<int64_t>& chunk_start,
                                        const std::vector<int64_t>& chunk_length, std::vector<int64_t>& order,
                                        std::mt19937_64& rng) {
  std::shuffle(order.begin(), order.end(), rng);
  std::vector<Minibatch> out;
  if (chunk_start.empty()) {
    for (int64_t start = 0; start + mb <= n || (start == 0 && n < mb); start += mb) {
      const int64_t len = std::min(mb, n - start);
      out.push_back({std::vector<int64_t>(order.begin() + start, order.begin() + start + len), {}});
      if (n < mb) break;
    }
    return out;
  }
  Minibatch next;
  for (const int64_t chunk : order) {
    next.chunks.push_back(chunk);
    for (int64_t t = 0; t < chunk_length[chunk]; ++t) next.rows.push_back(chunk_start[chunk] + t);
    if (static_cast<int64_t>(next.rows.size()) >= mb) out.push_back(std::move(next)), next = {};
  }
  if (out.empty()) out.push_back(std::move(next));
  return out;
}

}  // namespace marla
