// The PPO loss terms on tensors (internal to learner/: includes LibTorch).
#ifndef MARLA_LEARNER_PPO_LOSS_H_
#define MARLA_LEARNER_PPO_LOSS_H_

#include <torch/torch.h>

namespace marla {

// Logits with illegal actions pushed to a large negative value (not -inf, so 0 * logit stays 0).
torch::Tensor MaskLogits(const torch::Tensor& logits, const torch::Tensor& legal);

struct PpoLossTerms {
  torch::Tensor surrogate;  // -mean(min(r A, clip(r, 1-eps, 1+eps) A))
  torch::Tensor kl;         // mean KL(old || new) over the legal actions
  torch::Tensor entropy;    // mean entropy of the new policy
  torch::Tensor log_prob;   // new log-probability of the taken actions
  torch::Tensor ratio;      // new / behaviour probability of the taken actions
};

// logits / old_logits: masked [n, A]; actions [n] int64; behaviour_log_prob, advantages [n].
PpoLossTerms ComputePpoLoss(const torch::Tensor& logits, const torch::Tensor& old_logits, const torch::Tensor& actions,
                            const torch::Tensor& behaviour_log_prob, const torch::Tensor& advantages, double clip);

}  // namespace marla

#endif  // MARLA_LEARNER_PPO_LOSS_H_
