#include "policies/actor_policy.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <numeric>
#include <stdexcept>
#include <string>

#include "policies/observation_model.h"

namespace marla {

float LegalLogProb(const float* z, const uint8_t* legal, int num_actions, int32_t action) {
  double top = -INFINITY;
  for (int a = 0; a < num_actions; ++a) {
    if (legal[a] && z[a] > top) top = z[a];
  }
  double sum = 0.0;
  for (int a = 0; a < num_actions; ++a) sum += legal[a] ? std::exp(z[a] - top) : 0.0;
  return static_cast<float>(z[action] - top - std::log(sum));
}

void BehaviourLogProbs(const ActorNetwork& network, const float* observations, const uint8_t* legal,
                       const int32_t* actions, int64_t n, std::vector<float>& out, const uint8_t* last) {
  const int obs = network.observation_size(), a_size = network.num_actions();
  out.resize(static_cast<size_t>(n));
  ActorNetwork::RowMatrix logits;
  if (!network.recurrent()) {
    constexpr int64_t kChunk = 256;  // bounds the scratch memory of one forward pass
    for (int64_t start = 0; start < n; start += kChunk) {
      const int rows = static_cast<int>(std::min(kChunk, n - start));
      network.Logits(observations + start * obs, rows, logits);
      for (int i = 0; i < rows; ++i) {
        const int64_t row = start + i;
        out[row] =
            LegalLogProb(logits.data() + static_cast<size_t>(i) * a_size, legal + row * a_size, a_size, actions[row]);
      }
    }
    return;
  }
  if (last == nullptr) throw std::invalid_argument("BehaviourLogProbs: a recurrent actor needs the trajectory ends");
  // The trajectories step together: at step t, every trajectory longer than t acts once, each
  // from its own state (zero at its first step), as ActorPolicy played them.
  std::vector<int64_t> starts;
  for (int64_t i = 0; i < n; ++i) {
    if (i == 0 || last[i - 1]) starts.push_back(i);
  }
  const size_t width = static_cast<size_t>(network.memory_size());
  std::vector<float> memory(starts.size() * width, 0.0f), step_obs, step_memory;
  std::vector<size_t> active(starts.size());
  std::iota(active.begin(), active.end(), size_t{0});
  for (int64_t t = 0; !active.empty(); ++t) {
    step_obs.resize(active.size() * obs);
    step_memory.resize(active.size() * width);
    for (size_t i = 0; i < active.size(); ++i) {
      std::copy_n(observations + (starts[active[i]] + t) * obs, obs, &step_obs[i * obs]);
      std::copy_n(&memory[active[i] * width], width, &step_memory[i * width]);
    }
    network.Logits(step_obs.data(), static_cast<int>(active.size()), logits, step_memory.data());
    size_t kept = 0;
    for (size_t i = 0; i < active.size(); ++i) {
      const int64_t row = starts[active[i]] + t;
      out[row] =
          LegalLogProb(logits.data() + static_cast<size_t>(i) * a_size, legal + row * a_size, a_size, actions[row]);
      std::copy_n(&step_memory[i * width], width, &memory[active[i] * width]);
      if (!last[row] && row + 1 < n) active[kept++] = active[i];
    }
    active.resize(kept);
  }
}

namespace {

// env.peer_evidence is on by default, so an actor trained without it (or with it, on a config
// that turns it off) differs from the scenario by exactly the M evidence values.
std::string PeerEvidenceHint(const ActorNetwork& network, const EnvSpec& spec) {
  const int extra = spec.observation_size() - network.observation_size();
  if (network.num_actions() != spec.num_actions() || std::abs(extra) != spec.num_processes) return "";
  return extra > 0 ? "; the actor was trained without peer evidence: set env { peer_evidence: false } to play it"
                   : "; the actor was trained with peer evidence: set env { peer_evidence: true } to play it";
}

}  // namespace

void CheckActorFitsSpec(const ActorNetwork& network, const EnvSpec& spec) {
  if (network.observation_size() != spec.observation_size() || network.num_actions() != spec.num_actions()) {
    throw WeightsError("actor expects observations of " + std::to_string(network.observation_size()) + " and " +
                       std::to_string(network.num_actions()) + " actions, but the scenario has " +
                       std::to_string(spec.observation_size()) + " and " + std::to_string(spec.num_actions()) + " (" +
                       spec.Describe() + ")" + PeerEvidenceHint(network, spec));
  }
}

ActorPolicy::ActorPolicy(std::shared_ptr<const ActorNetwork> network, const EnvSpec& spec, bool greedy, uint64_t seed,
                         std::string name)
    : network_(std::move(network)),
      spec_(spec),
      greedy_(greedy),
      name_(std::move(name)),
      obs_size_(spec.observation_size()),
      num_actions_(spec.num_actions()),
      streams_(seed, 0xAC7),
      weights_(spec.num_actions()) {
  CheckActorFitsSpec(*network_, spec_);
  if (spec_.has_peer_evidence() && !spec_.peer_evidence_model) {
    throw WeightsError(name_ +
                       ": an actor that observes peer evidence needs the increments it observes through "
                       "(a checkpoint's, or the scenario's: WithObservationModel)");
  }
}

void ActorPolicy::set_network(std::shared_ptr<const ActorNetwork> network) {
  CheckActorFitsSpec(*network, spec_);
  network_ = std::move(network);
}

// An actor whose observation model travels with it (a checkpoint's) acts only in an env that
// observes through the same increments: anything else would feed it inputs it was not trained on.
void ActorPolicy::CheckObservesLikeTraining(const VecEnv& env) {
  const PeerEvidenceModel* observed = env.peer_evidence_model();
  if (spec_.peer_evidence_model && observed && observed != spec_.peer_evidence_model.get()) {
    const std::string difference = PeerEvidenceDifference(*observed, *spec_.peer_evidence_model);
    if (!difference.empty()) {
      throw WeightsError(name_ +
                         ": the env computes peer evidence with other increments than the actor was trained on (" +
                         difference + "); make the env from the policy's scenario (SpecObservedBy)");
    }
  }
  checked_model_ = observed;
}

void ActorPolicy::Act(const VecEnv& env, std::span<int32_t> actions, std::span<int32_t> declarations) {
  const int k_agents = env.num_agents();
  const size_t slots = static_cast<size_t>(env.num_envs()) * k_agents;
  if (taken_.size() != slots) {
    obs_.resize(slots * obs_size_);
    legal_.resize(slots * num_actions_);
    logp_.resize(slots);
    taken_.resize(slots);
  }
  if (env.peer_evidence_model() != checked_model_) CheckObservesLikeTraining(env);
  slots_.clear();
  streams_.Sync(env);
  ForEachActiveSlot(env, [&](int s, int, int) {
    const size_t i = slots_.size();
    slots_.push_back(s);
    env.WriteObservation(s, &obs_[i * obs_size_]);
    env.WriteLegalActions(s, &legal_[i * num_actions_]);
  });
  const int n = static_cast<int>(slots_.size());
  if (n == 0) return;
  float* memory = nullptr;
  if (network_->recurrent()) {
    // Each slot's state: zeros when its episode is not the one it was carried through.
    const size_t width = static_cast<size_t>(network_->memory_size());
    if (memory_.size() != slots * width) {
      memory_.assign(slots * width, 0.0f);
      memory_episode_.assign(slots, -1);
    }
    step_memory_.resize(static_cast<size_t>(n) * width);
    for (int i = 0; i < n; ++i) {
      const int s = slots_[i];
      const int64_t episode = env.episode_index(s / k_agents);
      if (memory_episode_[s] != episode) {
        std::fill_n(&memory_[s * width], width, 0.0f);
        memory_episode_[s] = episode;
      }
      std::copy_n(&memory_[s * width], width, &step_memory_[i * width]);
    }
    memory = step_memory_.data();
  }
  network_->Logits(obs_.data(), n, logits_, memory);
  if (memory != nullptr) {
    const size_t width = static_cast<size_t>(network_->memory_size());
    for (int i = 0; i < n; ++i) std::copy_n(&step_memory_[i * width], width, &memory_[slots_[i] * width]);
  }
  for (int i = 0; i < n; ++i) {
    const uint8_t* legal = &legal_[static_cast<size_t>(i) * num_actions_];
    const float* z = logits_.data() + static_cast<size_t>(i) * num_actions_;
    double top = -INFINITY;
    int best = -1;
    for (int a = 0; a < num_actions_; ++a) {
      if (legal[a] && z[a] > top) top = z[a], best = a;
    }
    double sum = 0.0;
    for (int a = 0; a < num_actions_; ++a) sum += weights_[a] = legal[a] ? std::exp(z[a] - top) : 0.0;
    int pick = best;
    if (!greedy_) {
      double u = streams_.at(slots_[i]).Uniform() * sum;
      for (int a = 0; a < num_actions_; ++a) {
        if (!legal[a]) continue;
        pick = a;
        u -= weights_[a];
        if (u < 0.0) break;
      }
    }
    taken_[i] = pick;
    logp_[i] = static_cast<float>(z[pick] - top - std::log(sum));  // as LegalLogProb, reusing top and sum
    actions[slots_[i]] = pick;
    declarations[slots_[i]] = kRuleDeclaration;
  }
}

}  // namespace marla
