// ActorPolicy: a learned actor as a TeamPolicy, in decentralized execution: agent k's action
// depends only on its own observation (its posterior and the messages it received). Illegal
// actions (processes outside the access set, sampling past the horizon) get probability 0.
//
// Sampling uses per-(episode, agent) random streams, so evaluations use common random numbers
// like the classical policies. `greedy` takes the most likely legal action instead.
//
// A recurrent actor's state is kept per (env, agent) slot and starts at zero whenever the slot's
// episode index changes (VecEnv::episode_index), so each agent carries its own memory through its
// own episode, in the simulator as in the deployed agent.
//
// After each Act(), the records of the agents that acted (observation, legal mask, action,
// log-probability) are available in acting order, for trajectory collection.
#ifndef MARLA_POLICIES_ACTOR_POLICY_H_
#define MARLA_POLICIES_ACTOR_POLICY_H_

#include <memory>
#include <string>
#include <vector>

#include "env/rng.h"
#include "evaluation/policy.h"
#include "policies/actor.h"

namespace marla {

class ActorPolicy : public TeamPolicy {
 public:
  // Throws WeightsError when the network does not fit the spec.
  ActorPolicy(std::shared_ptr<const ActorNetwork> network, const EnvSpec& spec, bool greedy, uint64_t seed,
              std::string name);

  std::string name() const override { return name_; }
  // The increments of the spec it was made with (a checkpoint's, attached by MakePolicy).
  std::shared_ptr<const PeerEvidenceModel> observation_model() const override { return spec_.peer_evidence_model; }
  void Act(const VecEnv& env, std::span<int32_t> actions, std::span<int32_t> declarations) override;
  void set_network(std::shared_ptr<const ActorNetwork> network);
  const ActorNetwork& network() const { return *network_; }

  int acted() const { return static_cast<int>(slots_.size()); }
  int slot(int i) const { return slots_[i]; }
  const float* observation(int i) const { return &obs_[static_cast<size_t>(i) * obs_size_]; }
  const uint8_t* legal(int i) const { return &legal_[static_cast<size_t>(i) * num_actions_]; }
  int32_t action(int i) const { return taken_[i]; }
  float log_prob(int i) const { return logp_[i]; }

 private:
  void CheckObservesLikeTraining(const VecEnv& env);

  std::shared_ptr<const ActorNetwork> network_;
  EnvSpec spec_;
  // The increments of the last env found to observe as the actor was trained.
  const PeerEvidenceModel* checked_model_ = nullptr;
  bool greedy_;
  std::string name_;
  int obs_size_, num_actions_;
  std::vector<int> slots_;
  std::vector<float> obs_, logp_;
  std::vector<uint8_t> legal_;
  std::vector<int32_t> taken_;
  EpisodeStreams streams_;
  std::vector<double> weights_;  // unnormalised probabilities of one agent's actions
  ActorNetwork::RowMatrix logits_;
  // Recurrent actors: per slot, the state and the episode it belongs to; the acting rows' states.
  std::vector<float> memory_, step_memory_;
  std::vector<int64_t> memory_episode_;
};

// The log-probability of `action` under softmax(logits) restricted to the legal actions,
// computed as ActorPolicy computes the behaviour log-probability it reports.
float LegalLogProb(const float* logits, const uint8_t* legal, int num_actions, int32_t action);
// The same for n rows at once (observations row-major): what the learner recomputes to check
// that a batch came from the granted policy. A recurrent actor reads the rows as agent
// trajectories, each contiguous and in time order, ending where `last` is 1 (required then):
// its state starts at zero at each trajectory's first row.
void BehaviourLogProbs(const ActorNetwork& network, const float* observations, const uint8_t* legal,
                       const int32_t* actions, int64_t n, std::vector<float>& out, const uint8_t* last = nullptr);

// Checks that a network fits a spec (observation size, number of actions); throws WeightsError.
void CheckActorFitsSpec(const ActorNetwork& network, const EnvSpec& spec);

}  // namespace marla

#endif  // MARLA_POLICIES_ACTOR_POLICY_H_
