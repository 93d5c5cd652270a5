// TorchActor: the shared actor as a LibTorch module, the training twin of policies/actor.h's
// ActorNetwork. Same kinds (MLP, PERMUTATION_EQUIVARIANT), same features, same layer order;
// Export() writes the weights message ActorNetwork::FromProto reads, and a test holds the two
// within 1e-5 on random inputs.
//
// Private to learner/: this header includes torch/torch.h.
#ifndef MARLA_LEARNER_TORCH_ACTOR_H_
#define MARLA_LEARNER_TORCH_ACTOR_H_

#include <torch/torch.h>

#include <vector>

#include "env/env_spec.h"
#include "marla/config.pb.h"
#include "marla/policy.pb.h"

namespace marla {

// A Linear layer; with `orthogonal`, orthogonal weights of this gain and zero bias (else
// LibTorch's default init). The actor's and the critic's layers are all made here.
torch::nn::Linear MakeLinear(int inputs, int outputs, bool orthogonal, double gain);

class TorchActorImpl : public torch::nn::Module {
 public:
  // ppo.actor picks the kind, ppo.actor_hidden the hidden widths (validated config).
  TorchActorImpl(const EnvSpec& spec, const PpoConfig& ppo);

  // obs [B, observation_size] -> logits [B, num_actions] (unmasked).
  torch::Tensor forward(const torch::Tensor& obs);

  // Sets the output bias of the stop actions (the stop logit, or every "declare m" logit).
  void SetStopBias(double bias);

  // Whether the "declare i" logits carry ln p_i (equivariant, LEARNED, declare_from_posterior):
  // then the M declarations together stop like one action.
  bool declares_from_posterior() const { return declare_from_posterior_; }

  // The weights message, policy_version left unset.
  ActorWeights Export() const;

 private:
  torch::Tensor EquivariantForward(const torch::Tensor& obs);

  bool equivariant_, peer_counts_, peer_evidence_, declare_from_posterior_ = false;
  int num_processes_, peers_, peer_width_, observation_size_, num_actions_;
  // MLP: hidden layers then the output layer, registered as "0", "2", ... like the
  // torch::nn::Sequential of earlier checkpoints (Tanh took the odd indices), so they load.
  // Equivariant: per-process hidden layers then the per-process head.
  std::vector<torch::nn::Linear> layers_;
  torch::nn::Linear stop_head_{nullptr};  // equivariant with a single stop action only
};
TORCH_MODULE(TorchActor);

}  // namespace marla

#endif  // MARLA_LEARNER_TORCH_ACTOR_H_
