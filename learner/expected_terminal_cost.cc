#include "learner/expected_terminal_cost.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "env/episode_draws.h"

namespace marla {
namespace {

[[noreturn]] void Refuse(const std::string& what) {
  throw std::invalid_argument("ReplaceTerminalCostsByExpectation: " + what);
}

}  // namespace

int64_t ReplaceTerminalCostsByExpectation(const EnvSpec& spec, const TrajectoryBatch& batch, std::span<float> reward) {
  const int64_t n = batch.steps();
  const int m = spec.num_processes, k_agents = spec.num_agents, obs = batch.observation_size;
  if (static_cast<int64_t>(reward.size()) != n || static_cast<int64_t>(batch.last.size()) != n ||
      static_cast<int64_t>(batch.agent.size()) != n || static_cast<int64_t>(batch.anomaly.size()) != n ||
      static_cast<int64_t>(batch.observation.size()) != n * obs || obs < m) {
    Refuse("the batch's columns do not have one entry per step (" + std::to_string(n) +
           " steps; the anomaly column is needed)");
  }
  std::vector<int64_t> last_step(k_agents);
  std::vector<int32_t> declaration(k_agents);
  std::vector<int> samples(k_agents);
  std::vector<double> log_pooled(m), weights(m);
  int64_t replaced = 0;
  int64_t t = 0;
  while (t < n) {
    const int32_t anomaly = batch.anomaly[t];
    if (anomaly < 0 || anomaly >= m) Refuse("anomaly " + std::to_string(anomaly) + " at step " + std::to_string(t));
    std::fill(log_pooled.begin(), log_pooled.end(), 0.0);
    for (int k = 0; k < k_agents; ++k) {
      const int64_t start = t;
      while (t < n && batch.last[t] == 0) ++t;
      if (t >= n)
        Refuse("the episode ending the batch has " + std::to_string(k) + " of " + std::to_string(k_agents) +
               " agent trajectories");
      if (batch.agent[t] != k || batch.anomaly[t] != anomaly) {
        Refuse("step " + std::to_string(t) + " ends a trajectory of agent " + std::to_string(batch.agent[t]) +
               " (anomaly " + std::to_string(batch.anomaly[t]) + ") where agent " + std::to_string(k) +
               " of the episode (anomaly " + std::to_string(anomaly) + ") was due");
      }
      const float* posterior = &batch.observation[t * obs];
      double sum = 0;
      for (int i = 0; i < m; ++i) {
        weights[i] = std::max(0.0, static_cast<double>(posterior[i]));
        sum += weights[i];
        log_pooled[i] += weights[i] > 0 ? std::log(weights[i]) : -std::numeric_limits<double>::infinity();
      }
      const int32_t action = spec.BaseAction(batch.action[t]);
      if (action < m || batch.action[t] >= spec.num_actions()) {
        Refuse("step " + std::to_string(t) + " ends a trajectory with action " + std::to_string(action) +
               ", not a stop");
      }
      declaration[k] =
          spec.declaration == LEARNED ? action - m : SummarizeBelief(spec, k, weights.data(), sum).declaration;
      last_step[k] = t;
      samples[k] = static_cast<int>(t - start);
      ++t;
    }
    for (int i = 0; i < m; ++i) log_pooled[i] -= (k_agents - 1) * std::log(spec.prior[i]);
    const double top = *std::max_element(log_pooled.begin(), log_pooled.end());
    if (!std::isfinite(top)) continue;  // the posteriors exclude each other: keep the realised cost
    // J plus horizon penalties, as the env scores the episode; the penalties cancel below.
    auto terminal_cost = [&](int h) { return ScoreEpisode(spec, h, samples, declaration).terminal_cost; };
    double mass = 0, expected = 0;
    for (int i = 0; i < m; ++i) {
      const double p = std::exp(log_pooled[i] - top);
      mass += p;
      expected += p * terminal_cost(i);
    }
    expected /= mass;
    const float change = static_cast<float>(terminal_cost(anomaly) - expected);
    for (int k = 0; k < k_agents; ++k) reward[last_step[k]] += change;
    ++replaced;
  }
  return replaced;
}

}  // namespace marla
