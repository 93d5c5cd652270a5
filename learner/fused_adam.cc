#include "learner/fused_adam.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "learner/vector_clones.h"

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

// The two loops over a parameter, compiled for AVX-512, AVX2 and baseline x86-64
// (MARLA_VECTOR_CLONES; -fno-math-errno on this file lets the sqrt vectorise).

// The sum of g_i², in 16 float lanes (the order torch's vectorised norm also sums in lanes), the
// lanes added in double.
MARLA_VECTOR_CLONES double SumOfSquares(const float* __restrict g, int64_t n) {
  constexpr int kLanes = 16;
  float lanes[kLanes] = {};
  int64_t i = 0;
  for (; i + kLanes <= n; i += kLanes) {
    for (int k = 0; k < kLanes; ++k) lanes[k] += g[i + k] * g[i + k];
  }
  double sum = 0;
  for (; i < n; ++i) sum += static_cast<double>(g[i]) * g[i];
  for (float lane : lanes) sum += lane;
  return sum;
}

struct AdamCoefficients {
  float clip, beta1, rest1, beta2, rest2, root_correction2, eps, step_size;
};

// Adam's moment and parameter updates for gradients scaled by c.clip, in the order of
// operations of torch::optim::Adam::step; then the gradient is zeroed.
MARLA_VECTOR_CLONES void AdamLoop(float* __restrict w, float* __restrict g, float* __restrict m, float* __restrict v,
                                  int64_t n, AdamCoefficients c) {
  for (int64_t i = 0; i < n; ++i) {
    const float gi = g[i] * c.clip;
    m[i] = m[i] * c.beta1 + gi * c.rest1;
    v[i] = v[i] * c.beta2 + gi * gi * c.rest2;
    w[i] -= c.step_size * (m[i] / (std::sqrt(v[i]) / c.root_correction2 + c.eps));
    g[i] = 0.0f;
  }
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
      sum_squares += SumOfSquares(grad.data_ptr<float>(), grad.numel());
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
      AdamCoefficients c;
      c.clip = clip;
      c.beta1 = static_cast<float>(beta1);
      c.rest1 = static_cast<float>(1 - beta1);
      c.beta2 = static_cast<float>(beta2);
      c.rest2 = static_cast<float>(1 - beta2);
      c.root_correction2 = static_cast<float>(std::sqrt(correction2));
      c.eps = static_cast<float>(e.options->eps());
      c.step_size = static_cast<float>(e.options->lr() / correction1);
      TORCH_CHECK(state.exp_avg().is_contiguous() && state.exp_avg_sq().is_contiguous(),
                  "ClippedAdamStep: the optimizer's moments are not contiguous");
      AdamLoop(e.param.data_ptr<float>(), e.grad.data_ptr<float>(), state.exp_avg().data_ptr<float>(),
               state.exp_avg_sq().data_ptr<float>(), e.param.numel(), c);
    }
    return norm;
  }
  for (Entry& e : entries) std::fill_n(e.grad.data_ptr<float>(), e.grad.numel(), 0.0f);
  return norm;
}

}  // namespace marla
