// The PPO loss terms on tensors (internal to learner/: includes LibTorch).
#ifndef MARLA_LEARNER_PPO_LOSS_H_
#define MARLA_LEARNER_PPO_LOSS_H_

#include <torch/torch.h>

namespace marla {

// Logits with illegal actions pushed to a large negative value (not -inf, so 0 * logit stays 0).
torch::Tensor MaskLogits(const torch::Tensor& logits, const torch::Tensor& legal);

struct PpoLossTerms {
  torch::Tensor surrogate;      // -mean(min(r A, clip(r, 1-eps, 1+eps) A))
  torch::Tensor kl;             // mean KL(old || new) over the legal actions
  torch::Tensor entropy;        // mean entropy of the new policy
  torch::Tensor clip_fraction;  // share of the rows with |r - 1| > eps (no gradient)
};

// The policy before an update, for the KL term: log_softmax of its masked logits, and exp of it,
// [n, A] (computed once per update).
struct OldPolicy {
  torch::Tensor log_prob, prob;

  static OldPolicy FromMaskedLogits(const torch::Tensor& masked_logits);
  OldPolicy Rows(const torch::Tensor& index) const;  // the rows `index` (int64)
};

// logits: the actor's [n, A], unmasked; legal [n, A] bool; old: the policy before the update,
// its rows for these steps; actions [n]
// int64; behaviour_log_prob, advantages [n]. r = new / behaviour probability of the action
// taken. One autograd function, forward and backward each one pass over the rows: what
// log_softmax, gather, exp, clamp, min and the means compute as separate LibTorch calls (a test
// holds it to those expressions), about forty calls a minibatch fewer.
PpoLossTerms ComputePpoLoss(const torch::Tensor& logits, const torch::Tensor& legal, const OldPolicy& old,
                            const torch::Tensor& actions, const torch::Tensor& behaviour_log_prob,
                            const torch::Tensor& advantages, double clip);

}  // namespace marla

#endif  // MARLA_LEARNER_PPO_LOSS_H_
