// The PPO loss terms on tensors (internal to learner/: includes LibTorch).
#ifndef MARLA_LEARNER_PPO_LOSS_H_
#define MARLA_LEARNER_PPO_LOSS_H_

#include <torch/torch.h>

#include "learner/action_logits.h"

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
// [n, A] (computed once per update); for factored logits the base actions' [n, A] and the
// symbols' [n, S] apart (the symbols' undefined otherwise).
struct OldPolicy {
  torch::Tensor log_prob, prob;
  torch::Tensor symbol_log_prob, symbol_prob;

  static OldPolicy FromMaskedLogits(const torch::Tensor& masked_logits);
  // `legal`: the mask of logits.base (for factored logits, of the base actions).
  static OldPolicy FromLogits(const ActionLogits& logits, const torch::Tensor& legal);
  bool factored() const { return symbol_log_prob.defined(); }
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

// The same terms for ActionLogits. Joint logits go to the function above. Factored ones: `legal`
// is the base actions' mask [n, A], every symbol going with every legal base action (as a
// VecEnv writes it, and CheckBatchFitsScenario holds a batch to), `old` factored, and actions
// joint (s * A + a). Then log p(s A + a) = log p_base(a) + log p_symbol(s), and the KL and the
// entropy are the sums of the factors': the joint loss's values and gradients (a test holds
// them within 1e-5), in LibTorch expressions on S + A values a row instead of S * A.
PpoLossTerms ComputePpoLoss(const ActionLogits& logits, const torch::Tensor& legal, const OldPolicy& old,
                            const torch::Tensor& actions, const torch::Tensor& behaviour_log_prob,
                            const torch::Tensor& advantages, double clip);

}  // namespace marla

#endif  // MARLA_LEARNER_PPO_LOSS_H_
