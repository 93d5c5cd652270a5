// ActionLogits: an actor's logits for a batch of rows, as its heads give them (internal to
// learner/: includes LibTorch).
//
// The equivariant actor under LEARNED_SYMBOLS chooses its symbol apart from its base action
// (policies/actor.h): action symbol * A + a has logit base[a] + symbols[symbol]. Training on the
// two factors instead of their [B, S * A] sum touches S + A values a row instead of S * A, and
// an 8-bit alphabet's joint logits are 256 times the base actions'.
#ifndef MARLA_LEARNER_ACTION_LOGITS_H_
#define MARLA_LEARNER_ACTION_LOGITS_H_

#include <torch/torch.h>

namespace marla {

struct ActionLogits {
  // Factored: the base actions' logits [B, A]. Otherwise the whole [B, num_actions] logits.
  torch::Tensor base;
  // Factored: the symbols' logits [B, S]. Undefined for every other actor.
  torch::Tensor symbols;

  bool factored() const { return symbols.defined(); }
  // [B, num_actions]: `base`, or symbols[s] + base[a] at s * A + a.
  torch::Tensor Joint() const {
    if (!factored()) return base;
    return (symbols.unsqueeze(2) + base.unsqueeze(1)).reshape({base.size(0), symbols.size(1) * base.size(1)});
  }
  ActionLogits Rows(const torch::Tensor& index) const {  // the rows `index` (int64) of each
    return {base.index_select(0, index), factored() ? symbols.index_select(0, index) : torch::Tensor()};
  }
};

}  // namespace marla

#endif  // MARLA_LEARNER_ACTION_LOGITS_H_
