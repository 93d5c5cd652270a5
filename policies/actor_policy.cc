#include "policies/actor_policy.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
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
                       const int32_t* actions, int64_t n, std::vector<float>& out) {
  const int obs = network.observation_size(), a_size = network.num_actions();
  out.resize(static_cast<size_t>(n));
  ActorNetwork::RowMatrix logits;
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
  network_->Logits(obs_.data(), n, logits_);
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
