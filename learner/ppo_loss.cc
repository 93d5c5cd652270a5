#include "learner/ppo_loss.h"

namespace marla {

torch::Tensor MaskLogits(const torch::Tensor& logits, const torch::Tensor& legal) {
  return torch::where(legal, logits, torch::full_like(logits, -1e9));
}

PpoLossTerms ComputePpoLoss(const torch::Tensor& logits, const torch::Tensor& old_logits, const torch::Tensor& actions,
                            const torch::Tensor& behaviour_log_prob, const torch::Tensor& advantages, double clip) {
  PpoLossTerms out;
  const auto log_p = torch::log_softmax(logits, -1);
  const auto old_log_p = torch::log_softmax(old_logits, -1);
  out.log_prob = log_p.gather(1, actions.unsqueeze(1)).squeeze(1);
  out.ratio = torch::exp(out.log_prob - behaviour_log_prob);
  const auto unclipped = out.ratio * advantages;
  const auto clipped = torch::clamp(out.ratio, 1.0 - clip, 1.0 + clip) * advantages;
  out.surrogate = -torch::min(unclipped, clipped).mean();
  const auto p_old = torch::exp(old_log_p);
  out.kl = (p_old * (old_log_p - log_p)).sum(-1).mean();
  out.entropy = -(torch::exp(log_p) * log_p).sum(-1).mean();
  return out;
}

}  // namespace marla
