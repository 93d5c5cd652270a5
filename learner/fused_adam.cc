#include "learner/fused_adam.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace marla {
namespace {

torch::optim::AdamParamState& StateOf(torch::optim::Adam& optimizer, const torch::Tensor& p) {
  // The key torch::optim::Adam files each parameter's state under.
  const std::string key = c10::guts::to_string(p.unsafeGetTensorImpl());
  auto& states = optimizer.state();
  auto found = states.find(key);
  if (found == states.end()) {
    auto state = std::make_unique<torch::optim::AdamParamState>();
    state->step(0);
    state->exp_avg(torch::zeros_like(p, torch::MemoryFormat::Preserve));
    state->exp_avg_sq(torch::zeros_like(p, torch::MemoryFormat::Preserve));
    found = states.emplace(key, std::move(state)).first;
  }
  return static_cast<torch::optim::AdamParamState&>(*found->second);
}

}  // namespace

double ClippedAdamStep(torch::optim::Adam& optimizer, double max_norm) {
  torch::NoGradGuard no_grad;
  struct Entry {
    torch::Tensor param, grad;
    const torch::optim::AdamOptions* options;
  };
  std::vector<Entry> entries;
  double sum_squares = 0.0;
  for (auto& group : optimizer.param_groups()) {
    const auto& options = static_cast<const torch::optim::AdamOptions&>(group.options());
    if (options.weight_decay() != 0 || options.amsgrad()) {
      throw std::invalid_argument("ClippedAdamStep: weight decay and amsgrad are not implemented");
    }
    for (auto& p : group.params()) {
      const torch::Tensor& grad = p.grad();
      if (!grad.defined()) continue;
      TORCH_CHECK(p.scalar_type() == torch::kFloat32 && grad.scalar_type() == torch::kFloat32 && p.is_contiguous() &&
                      grad.is_contiguous(),
                  "ClippedAdamStep: float32 contiguous parameters and gradients only");
      const float* g = grad.data_ptr<float>();
      for (int64_t i = 0; i < grad.numel(); ++i) sum_squares += static_cast<double>(g[i]) * g[i];
      entries.push_back({p, grad, &options});
    }
  }
  const double norm = std::sqrt(sum_squares);
  if (std::isfinite(norm)) {
    const float clip = static_cast<float>(std::min(1.0, max_norm / (norm + 1e-6)));
    for (Entry& e : entries) {
      auto& state = StateOf(optimizer, e.param);
      state.step(state.step() + 1);
      const double beta1 = std::get<0>(e.options->betas()), beta2 = std::get<1>(e.options->betas());
      const double correction1 = 1 - std::pow(beta1, state.step()), correction2 = 1 - std::pow(beta2, state.step());
      const float b1 = static_cast<float>(beta1), rest1 = static_cast<float>(1 - beta1);
      const float b2 = static_cast<float>(beta2), rest2 = static_cast<float>(1 - beta2);
      const float root_correction2 = static_cast<float>(std::sqrt(correction2));
      const float eps = static_cast<float>(e.options->eps());
      const float step_size = static_cast<float>(e.options->lr() / correction1);
      TORCH_CHECK(state.exp_avg().is_contiguous() && state.exp_avg_sq().is_contiguous(),
                  "ClippedAdamStep: the optimizer's moments are not contiguous");
      float* w = e.param.data_ptr<float>();
      const float* g = e.grad.data_ptr<float>();
      float* m = state.exp_avg().data_ptr<float>();
      float* v = state.exp_avg_sq().data_ptr<float>();
      for (int64_t i = 0; i < e.param.numel(); ++i) {
        const float gi = g[i] * clip;
        m[i] = m[i] * b1 + gi * rest1;
        v[i] = v[i] * b2 + gi * gi * rest2;
        w[i] -= step_size * (m[i] / (std::sqrt(v[i]) / root_correction2 + eps));
      }
    }
  }
  for (Entry& e : entries) std::fill_n(e.grad.data_ptr<float>(), e.grad.numel(), 0.0f);
  return norm;
}

}  // namespace marla
