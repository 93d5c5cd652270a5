#include "rollout_worker/collector.h"

#include <algorithm>

namespace marla {

RolloutCollector::RolloutCollector(const EnvSpec& spec, int num_envs, uint64_t seed, int64_t first_episode,
                                   double reward_shaping)
    : spec_(spec), env_(spec, num_envs, seed, /*max_episodes=*/0), seed_(seed), reward_shaping_(reward_shaping) {
  env_.set_next_episode(first_episode);
  const size_t slots = static_cast<size_t>(num_envs) * spec.num_agents;
  steps_.resize(slots);
  obs_.resize(slots);
  state_.resize(slots);
  legal_.resize(slots);
}

TrajectoryBatch RolloutCollector::Collect(const std::shared_ptr<const ActorNetwork>& actor, int64_t min_steps) {
  if (!policy_) {
    policy_ = std::make_unique<ActorPolicy>(actor, spec_, /*greedy=*/false, DeriveSeed(seed_, 0xB0B), "rollout");
  } else {
    policy_->set_network(actor);
  }
  const int k_agents = spec_.num_agents, obs_size = spec_.observation_size(), num_actions = spec_.num_actions();
  const int state_size = spec_.global_state_size();
  TrajectoryBatch batch;
  batch.observation_size = obs_size;
  batch.state_size = state_size;
  batch.num_actions = num_actions;
  batch.num_agents = k_agents;
  batch.policy_version = actor->policy_version();

  env_.set_max_episodes(-1);
  env_.FillIdleSlots();
  const size_t slots = static_cast<size_t>(env_.num_envs()) * k_agents;
  std::vector<int32_t> actions(slots, 0), declarations(slots, kRuleDeclaration);
  std::vector<float> state(state_size);
  std::vector<int> acted_index(slots, -1);
  int64_t steps_done = 0;
  bool draining = false;
  while (env_.any_live()) {
    policy_->Act(env_, actions, declarations);
    std::fill(acted_index.begin(), acted_index.end(), -1);
    for (int i = 0; i < policy_->acted(); ++i) acted_index[policy_->slot(i)] = i;
    // Record each acting agent's step with the global state of its env before the step.
    ForEachLiveEnv(env_, [&](int e) {
      std::fill(state.begin(), state.end(), 0.0f);
      for (int k = 0; k < k_agents; ++k) {
        const int i = acted_index[e * k_agents + k];
        if (i >= 0) std::copy_n(policy_->observation(i), obs_size, state.begin() + k * obs_size);
      }
      for (int k = 0; k < k_agents; ++k) {
        const int s = e * k_agents + k;
        const int i = acted_index[s];
        if (i < 0) continue;
        steps_[s].push_back({policy_->action(i), policy_->log_prob(i), 0.0f, env_.anomaly(e)});
        obs_[s].insert(obs_[s].end(), policy_->observation(i), policy_->observation(i) + obs_size);
        state_[s].insert(state_[s].end(), state.begin(), state.end());
        legal_[s].insert(legal_[s].end(), policy_->legal(i), policy_->legal(i) + num_actions);
      }
    });
    env_.Step(actions, declarations);
    steps_done += policy_->acted();
    for (int e = 0; e < env_.num_envs(); ++e) {
      // Rewards of this step: to every agent of the episode that has acted at all (the stopped
      // ones get it on their last step). Done episodes are flushed whole into the batch.
      if (!env_.done(e) && !env_.live(e)) continue;
      const float r = static_cast<float>(env_.reward(e));
      for (int k = 0; k < k_agents; ++k) {
        const int s = e * k_agents + k;
        if (!steps_[s].empty()) steps_[s].back().reward += r;
      }
      if (!env_.done(e)) continue;
      for (int k = 0; k < k_agents; ++k) {
        const int s = e * k_agents + k;
        if (reward_shaping_ > 0) Shape(s);
        for (size_t t = 0; t < steps_[s].size(); ++t) {
          batch.action.push_back(steps_[s][t].action);
          batch.log_prob.push_back(steps_[s][t].log_prob);
          batch.reward.push_back(steps_[s][t].reward);
          batch.agent.push_back(k);
          batch.anomaly.push_back(steps_[s][t].anomaly);
          batch.last.push_back(t + 1 == steps_[s].size() ? 1 : 0);
        }
        batch.observation.insert(batch.observation.end(), obs_[s].begin(), obs_[s].end());
        batch.state.insert(batch.state.end(), state_[s].begin(), state_[s].end());
        batch.legal.insert(batch.legal.end(), legal_[s].begin(), legal_[s].end());
        steps_[s].clear();
        obs_[s].clear();
        state_[s].clear();
        legal_[s].clear();
      }
    }
    for (int f = 0; f < env_.finished_count(); ++f) {
      const auto& fin = env_.finished(f);
      ++batch.episodes;
      batch.bayes_risk_sum += fin.bayes_risk;
      batch.wrong_sum += fin.wrong;
      batch.samples_sum += fin.total_samples;
    }
    if (!draining && steps_done >= min_steps) {
      draining = true;
      env_.set_max_episodes(env_.next_episode());
    }
  }
  return batch;
}

void RolloutCollector::Shape(int slot) {
  // Φ_t = −scale · (1 − max_i posterior_i) from the observation row of step t; Φ after the
  // last step (the agent has stopped) is 0.
  const int obs_size = spec_.observation_size(), m = spec_.num_processes;
  auto& steps = steps_[slot];
  auto phi = [&](size_t t) {
    const float* p = obs_[slot].data() + t * obs_size;
    return -reward_shaping_ * (1.0 - *std::max_element(p, p + m));
  };
  for (size_t t = 0; t < steps.size(); ++t) {
    const double next = t + 1 < steps.size() ? phi(t + 1) : 0.0;
    steps[t].reward += static_cast<float>(next - phi(t));
  }
}

}  // namespace marla
