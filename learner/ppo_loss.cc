#include "learner/ppo_loss.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace marla {
namespace {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

constexpr float kIllegalLogit = -1e9f;

class PpoLossFunction : public torch::autograd::Function<PpoLossFunction> {
 public:
  static variable_list forward(AutogradContext* ctx, const torch::Tensor& logits_in, const torch::Tensor& legal_in,
                               const torch::Tensor& old_log_prob_in, const torch::Tensor& old_prob_in,
                               const torch::Tensor& actions_in, const torch::Tensor& behaviour_in,
                               const torch::Tensor& advantages_in, double clip) {
    const torch::Tensor logits = logits_in.contiguous(), legal = legal_in.contiguous();
    const torch::Tensor old_log_prob = old_log_prob_in.contiguous(), old_prob = old_prob_in.contiguous();
    const torch::Tensor actions = actions_in.contiguous();
    const torch::Tensor behaviour = behaviour_in.contiguous(), advantages = advantages_in.contiguous();
    const int64_t n = logits.size(0), a = logits.size(1);
    // Saved for the backward pass: the new log-probabilities and probabilities, and per row the
    // surrogate's derivative in the taken action's log-probability, the old probabilities' sum
    // and the entropy.
    torch::Tensor log_prob = torch::empty({n, a}, logits.options()), prob = torch::empty({n, a}, logits.options());
    torch::Tensor row = torch::empty({n, 3}, logits.options());
    const float* z = logits.data_ptr<float>();
    const bool* ok = legal.data_ptr<bool>();
    const float *old_lp = old_log_prob.data_ptr<float>(), *old_p = old_prob.data_ptr<float>();
    const int64_t* act = actions.data_ptr<int64_t>();
    const float *blp = behaviour.data_ptr<float>(), *adv = advantages.data_ptr<float>();
    float *lp = log_prob.data_ptr<float>(), *pr = prob.data_ptr<float>(), *per_row = row.data_ptr<float>();
    const float low = static_cast<float>(1.0 - clip), high = static_cast<float>(1.0 + clip);
    double surrogate = 0, kl = 0, entropy = 0, clipped = 0;
    for (int64_t i = 0; i < n; ++i) {
      const float* zi = z + i * a;
      const bool* oki = ok + i * a;
      float *lpi = lp + i * a, *pi = pr + i * a;
      float top = kIllegalLogit;
      for (int64_t j = 0; j < a; ++j) {
        lpi[j] = oki[j] ? zi[j] : kIllegalLogit;
        top = std::max(top, lpi[j]);
      }
      float sum = 0;
      for (int64_t j = 0; j < a; ++j) {
        lpi[j] -= top;
        pi[j] = std::exp(lpi[j]);
        sum += pi[j];
      }
      const float log_sum = std::log(sum), inverse_sum = 1.0f / sum;
      float kl_i = 0, old_mass = 0, entropy_i = 0;
      for (int64_t j = 0; j < a; ++j) {
        lpi[j] -= log_sum;
        pi[j] *= inverse_sum;
        kl_i += old_p[i * a + j] * (old_lp[i * a + j] - lpi[j]);
        old_mass += old_p[i * a + j];
        entropy_i -= pi[j] * lpi[j];
      }
      TORCH_CHECK(act[i] >= 0 && act[i] < a, "ComputePpoLoss: action ", act[i], " outside 0..", a - 1);
      const float ratio = std::exp(lpi[act[i]] - blp[i]);
      const float unclipped = ratio * adv[i], clipped_term = std::clamp(ratio, low, high) * adv[i];
      surrogate -= std::min(unclipped, clipped_term);
      // min passes the gradient to the unclipped term when it is the smaller or they tie (a
      // tie splits it in halves, and the clipped half has the same derivative then).
      per_row[i * 3] = unclipped <= clipped_term ? -adv[i] * ratio : 0.0f;
      per_row[i * 3 + 1] = old_mass;
      per_row[i * 3 + 2] = entropy_i;
      kl += kl_i;
      entropy += entropy_i;
      clipped += std::abs(ratio - 1.0f) > static_cast<float>(clip) ? 1 : 0;
    }
    ctx->save_for_backward({log_prob, prob, row, old_prob, legal, actions});
    const auto scalar = [&](double sum) { return torch::full({}, sum / static_cast<double>(n), logits.options()); };
    torch::Tensor clip_fraction = scalar(clipped);
    ctx->mark_non_differentiable({clip_fraction});
    return {scalar(surrogate), scalar(kl), scalar(entropy), clip_fraction};
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &log_prob = saved[0], &prob = saved[1], &row = saved[2], &old_prob = saved[3],
                        &legal = saved[4], &actions = saved[5];
    const int64_t n = log_prob.size(0), a = log_prob.size(1);
    const auto grad = [&](int k) {
      return grad_outputs[k].defined() ? grad_outputs[k].item<float>() / static_cast<float>(n) : 0.0f;
    };
    const float g_surrogate = grad(0), g_kl = grad(1), g_entropy = grad(2);
    torch::Tensor d_logits = torch::empty({n, a}, log_prob.options());
    const float *lp = log_prob.data_ptr<float>(), *pr = prob.data_ptr<float>(), *per_row = row.data_ptr<float>();
    const float* old_p = old_prob.data_ptr<float>();
    const bool* ok = legal.data_ptr<bool>();
    const int64_t* act = actions.data_ptr<int64_t>();
    float* d = d_logits.data_ptr<float>();
    for (int64_t i = 0; i < n; ++i) {
      const float d_action = g_surrogate * per_row[i * 3], old_mass = per_row[i * 3 + 1];
      const float entropy_i = per_row[i * 3 + 2];
      for (int64_t j = 0; j < a; ++j) {
        const int64_t k = i * a + j;
        if (!ok[k]) {
          d[k] = 0;
          continue;
        }
        const float p = pr[k];
        // d lp_a / d z_j = [j = a] - p_j; d KL / d z_j = p_j sum(p_old) - p_old_j;
        // d H / d z_j = -p_j (lp_j + H).
        d[k] = d_action * ((j == act[i] ? 1.0f : 0.0f) - p) + g_kl * (p * old_mass - old_p[k]) -
               g_entropy * p * (lp[k] + entropy_i);
      }
    }
    return {d_logits,        torch::Tensor(), torch::Tensor(), torch::Tensor(),
            torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor()};
  }
};

}  // namespace

torch::Tensor MaskLogits(const torch::Tensor& logits, const torch::Tensor& legal) {
  return torch::where(legal, logits, torch::full_like(logits, kIllegalLogit));
}

OldPolicy OldPolicy::FromMaskedLogits(const torch::Tensor& masked_logits) {
  torch::NoGradGuard no_grad;
  OldPolicy old;
  old.log_prob = torch::log_softmax(masked_logits, -1).contiguous();
  old.prob = old.log_prob.exp();
  return old;
}

OldPolicy OldPolicy::FromLogits(const ActionLogits& logits, const torch::Tensor& legal) {
  OldPolicy old = FromMaskedLogits(MaskLogits(logits.base, legal));
  if (logits.factored()) {
    torch::NoGradGuard no_grad;
    old.symbol_log_prob = torch::log_softmax(logits.symbols, -1).contiguous();
    old.symbol_prob = old.symbol_log_prob.exp();
  }
  return old;
}

OldPolicy OldPolicy::Rows(const torch::Tensor& index) const {
  OldPolicy rows{log_prob.index_select(0, index), prob.index_select(0, index), {}, {}};
  if (factored()) {
    rows.symbol_log_prob = symbol_log_prob.index_select(0, index);
    rows.symbol_prob = symbol_prob.index_select(0, index);
  }
  return rows;
}

PpoLossTerms ComputePpoLoss(const torch::Tensor& logits, const torch::Tensor& legal, const OldPolicy& old,
                            const torch::Tensor& actions, const torch::Tensor& behaviour_log_prob,
                            const torch::Tensor& advantages, double clip) {
  const int64_t n = logits.size(0);
  TORCH_CHECK(logits.dim() == 2 && legal.sizes() == logits.sizes() && old.log_prob.sizes() == logits.sizes() &&
                  old.prob.sizes() == logits.sizes() && actions.dim() == 1 && actions.size(0) == n &&
                  behaviour_log_prob.sizes() == actions.sizes() && advantages.sizes() == actions.sizes() && n > 0,
              "ComputePpoLoss: the shapes do not fit: logits ", logits.sizes(), ", legal ", legal.sizes(),
              ", old log-probabilities ", old.log_prob.sizes(), ", actions ", actions.sizes(), ", behaviour ",
              behaviour_log_prob.sizes(), ", advantages ", advantages.sizes());
  TORCH_CHECK(logits.scalar_type() == torch::kFloat32 && old.log_prob.scalar_type() == torch::kFloat32 &&
                  old.prob.scalar_type() == torch::kFloat32 && behaviour_log_prob.scalar_type() == torch::kFloat32 &&
                  advantages.scalar_type() == torch::kFloat32 && legal.scalar_type() == torch::kBool &&
                  actions.scalar_type() == torch::kInt64,
              "ComputePpoLoss: float32 logits and log-probabilities, bool legal and int64 actions only");
  const variable_list out =
      PpoLossFunction::apply(logits, legal, old.log_prob, old.prob, actions, behaviour_log_prob, advantages, clip);
  return {out[0], out[1], out[2], out[3]};
}

PpoLossTerms ComputePpoLoss(const ActionLogits& logits, const torch::Tensor& legal, const OldPolicy& old,
                            const torch::Tensor& actions, const torch::Tensor& behaviour_log_prob,
                            const torch::Tensor& advantages, double clip) {
  if (!logits.factored()) {
    return ComputePpoLoss(logits.base, legal, old, actions, behaviour_log_prob, advantages, clip);
  }
  const int64_t n = logits.base.size(0), a = logits.base.size(1), s = logits.symbols.size(1);
  TORCH_CHECK(old.factored() && logits.base.dim() == 2 && logits.symbols.dim() == 2 && logits.symbols.size(0) == n &&
                  legal.sizes() == logits.base.sizes() && old.log_prob.sizes() == logits.base.sizes() &&
                  old.symbol_log_prob.sizes() == logits.symbols.sizes() && actions.dim() == 1 && actions.size(0) == n &&
                  behaviour_log_prob.sizes() == actions.sizes() && advantages.sizes() == actions.sizes() && n > 0,
              "ComputePpoLoss: the factored shapes do not fit: base ", logits.base.sizes(), ", symbols ",
              logits.symbols.sizes(), ", legal ", legal.sizes(), ", actions ", actions.sizes());
  TORCH_CHECK(actions.scalar_type() == torch::kInt64 && legal.scalar_type() == torch::kBool,
              "ComputePpoLoss: bool legal and int64 actions only");
  TORCH_CHECK(actions.min().item<int64_t>() >= 0 && actions.max().item<int64_t>() < s * a,
              "ComputePpoLoss: an action outside 0..", s * a - 1);
  const auto base_log_prob = torch::log_softmax(MaskLogits(logits.base, legal), -1);
  const auto symbol_log_prob = torch::log_softmax(logits.symbols, -1);
  const auto base_action = actions.remainder(a).unsqueeze(1), symbol = actions.div(a, "floor").unsqueeze(1);
  const auto log_prob = base_log_prob.gather(1, base_action).squeeze(1) + symbol_log_prob.gather(1, symbol).squeeze(1);
  const auto ratio = torch::exp(log_prob - behaviour_log_prob);
  PpoLossTerms terms;
  terms.surrogate = -torch::min(ratio * advantages, torch::clamp(ratio, 1.0 - clip, 1.0 + clip) * advantages).mean();
  terms.kl = ((old.prob * (old.log_prob - base_log_prob)).sum(-1) +
              (old.symbol_prob * (old.symbol_log_prob - symbol_log_prob)).sum(-1))
                 .mean();
  terms.entropy =
      -((base_log_prob.exp() * base_log_prob).sum(-1) + (symbol_log_prob.exp() * symbol_log_prob).sum(-1)).mean();
  {
    torch::NoGradGuard no_grad;
    terms.clip_fraction = ((ratio - 1.0).abs() > clip).to(torch::kFloat32).mean();
  }
  return terms;
}

}  // namespace marla
