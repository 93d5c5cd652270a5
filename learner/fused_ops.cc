#include "learner/fused_ops.h"

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "learner/vector_clones.h"
#include "policies/dense_kernels.h"

namespace marla {
namespace {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;
using RowMap = Eigen::Map<Eigen::ArrayXf>;
using ConstRowMap = Eigen::Map<const Eigen::ArrayXf>;

// own [B, M, W] (contiguous) · weight[:, :W]ᵀ + (context · weight[:, W:]ᵀ + bias) per sample,
// then tanh when asked: [B * M, H], contiguous. The per-process products and the tanh run in the
// Eigen actor's kernels (policies/dense_kernels.h), the ones it acts with.
torch::Tensor PerProcessProducts(const torch::Tensor& own, const torch::Tensor& context, const torch::Tensor& weight,
                                 const torch::Tensor& bias, bool tanh) {
  const int64_t b = own.size(0), m = own.size(1), w = own.size(2), h = weight.size(0);
  const torch::Tensor per_sample = torch::addmm(bias, context, weight.slice(1, w).t()).contiguous();  // [B, H]
  const torch::Tensor weight_t = weight.slice(1, 0, w).t().contiguous();                              // [W, H]
  torch::Tensor out = torch::empty({b * m, h}, own.options());
  AffineRows(own.data_ptr<float>(), b * m, static_cast<int>(w), weight_t.data_ptr<float>(), static_cast<int>(h),
             per_sample.data_ptr<float>(), m, tanh, out.data_ptr<float>());
  return out;
}

// x [R, I] · y [I, O] (y contiguous) -> [R, O], through the Eigen actor's kernel: with one
// dimension in the thousands and the others tens, faster here than LibTorch's mm.
torch::Tensor RowsTimes(const torch::Tensor& x_in, const torch::Tensor& y) {
  const torch::Tensor x = x_in.contiguous();
  const int64_t rows = x.size(0), inputs = x.size(1), outputs = y.size(1);
  const std::vector<float> zero(static_cast<size_t>(outputs), 0.0f);
  torch::Tensor out = torch::empty({rows, outputs}, x.options());
  AffineRows(x.data_ptr<float>(), rows, static_cast<int>(inputs), y.data_ptr<float>(), static_cast<int>(outputs),
             zero.data(), rows, false, out.data_ptr<float>());
  return out;
}

// The inputs' gradients of a per-process layer from dz = dL/d(pre-activation) [B * M, H] and
// its sum over the processes dsum [B, H].
variable_list LayerGradients(AutogradContext* ctx, const torch::Tensor& own, const torch::Tensor& context,
                             const torch::Tensor& weight, const torch::Tensor& dz, const torch::Tensor& dsum) {
  const int64_t b = own.size(0), m = own.size(1), w = own.size(2);
  const torch::Tensor d_weight = torch::cat({torch::mm(dz.t(), own.view({b * m, w})), torch::mm(dsum.t(), context)}, 1);
  torch::Tensor d_own, d_context;
  if (ctx->needs_input_grad(0)) d_own = RowsTimes(dz, weight.slice(1, 0, w).contiguous()).view({b, m, w});
  if (ctx->needs_input_grad(1)) d_context = torch::mm(dsum, weight.slice(1, w));
  return {d_own, d_context, d_weight, dsum.sum(0)};
}

// The loops of a per-process tanh layer's backward pass, compiled for AVX-512, AVX2 and baseline
// x86-64 (MARLA_VECTOR_CLONES). For each sample s, unit u and
// process i: dz = (dy + dpool_mean / M + [i is the first process whose y equals the pooled max]
// dpool_max) (1 - y²), and dsum = sum_i dz. y [B, M, H], pooled [B, 2H] ([mean, max]).
MARLA_VECTOR_CLONES
void PerProcessTanhLayerBackward(const float* __restrict y, const float* __restrict pooled, const float* __restrict dy,
                                 const float* __restrict dpool, int64_t b, int m, int h, float* __restrict dz,
                                 float* __restrict dsum) {
  std::vector<float> share(h);
  std::vector<int32_t> claimed(h);
  for (int64_t s = 0; s < b; ++s) {
    const float *mean_grad = dpool + s * 2 * h, *max_grad = mean_grad + h, *top = pooled + s * 2 * h + h;
    float* total = dsum + s * h;
    for (int u = 0; u < h; ++u) {
      share[u] = mean_grad[u] / static_cast<float>(m);
      claimed[u] = 0;
      total[u] = 0;
    }
    for (int i = 0; i < m; ++i) {
      const int64_t r = (s * m + i) * h;
      for (int u = 0; u < h; ++u) {
        const float yv = y[r + u];
        const int32_t hit = (claimed[u] == 0) & (yv == top[u]);
        claimed[u] |= hit;
        const float d = (dy[r + u] + share[u] + (hit ? max_grad[u] : 0.0f)) * (1.0f - yv * yv);
        dz[r + u] = d;
        total[u] += d;
      }
    }
  }
}

class TanhFunction : public torch::autograd::Function<TanhFunction> {
 public:
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& x_in) {
    const torch::Tensor x = x_in.contiguous();
    torch::Tensor y = torch::empty_like(x);
    RowMap(y.data_ptr<float>(), y.numel()) = ConstRowMap(x.data_ptr<float>(), x.numel()).tanh();
    ctx->save_for_backward({y});
    return y;
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    const torch::Tensor y = ctx->get_saved_variables()[0];
    const torch::Tensor dy = grad_outputs[0].contiguous();
    torch::Tensor dx = torch::empty_like(y);
    const ConstRowMap yv(y.data_ptr<float>(), y.numel());
    RowMap(dx.data_ptr<float>(), dx.numel()) = ConstRowMap(dy.data_ptr<float>(), dy.numel()) * (1.0f - yv * yv);
    return {dx};
  }
};

class DenseTanhFunction : public torch::autograd::Function<DenseTanhFunction> {
 public:
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& x_in, const torch::Tensor& weight,
                               const torch::Tensor& bias_in) {
    const torch::Tensor x = x_in.contiguous(), bias = bias_in.contiguous();
    const int64_t b = x.size(0), inputs = x.size(1), outputs = weight.size(0);
    const torch::Tensor weight_t = weight.t().contiguous();  // [I, O]
    torch::Tensor y = torch::empty({b, outputs}, x.options());
    AffineRows(x.data_ptr<float>(), b, static_cast<int>(inputs), weight_t.data_ptr<float>(), static_cast<int>(outputs),
               bias.data_ptr<float>(), b, true, y.data_ptr<float>());
    ctx->save_for_backward({x, weight, y});
    return y;
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &x = saved[0], &weight = saved[1], &y = saved[2];
    const torch::Tensor dy = grad_outputs[0].contiguous();
    torch::Tensor dz = torch::empty_like(y);
    const float *g = dy.data_ptr<float>(), *yv = y.data_ptr<float>();
    float* d = dz.data_ptr<float>();
    for (int64_t i = 0; i < y.numel(); ++i) d[i] = g[i] * (1.0f - yv[i] * yv[i]);
    torch::Tensor d_x;
    if (ctx->needs_input_grad(0)) d_x = RowsTimes(dz, weight.contiguous());
    return {d_x, torch::mm(dz.t(), x), dz.sum(0)};
  }
};

class PerProcessTanhLayerFunction : public torch::autograd::Function<PerProcessTanhLayerFunction> {
 public:
  static variable_list forward(AutogradContext* ctx, const torch::Tensor& own_in, const torch::Tensor& context,
                               const torch::Tensor& weight, const torch::Tensor& bias) {
    const torch::Tensor own = own_in.contiguous();
    const int64_t b = own.size(0), m = own.size(1), h = weight.size(0);
    const torch::Tensor hidden = PerProcessProducts(own, context, weight, bias, true).view({b, m, h});
    torch::Tensor pooled = torch::empty({b, 2 * h}, own.options());
    MeanMaxPool(hidden.data_ptr<float>(), b, static_cast<int>(m), static_cast<int>(h), pooled.data_ptr<float>());
    ctx->save_for_backward({own, context, weight, hidden, pooled});
    return {hidden, pooled};
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &own = saved[0], &context = saved[1], &weight = saved[2], &hidden = saved[3];
    const torch::Tensor& pooled = saved[4];
    const int64_t b = own.size(0), m = own.size(1), h = weight.size(0);
    const torch::Tensor dy = grad_outputs[0].contiguous(), dpool = grad_outputs[1].contiguous();
    torch::Tensor dz = torch::empty({b * m, h}, dy.options());
    torch::Tensor dsum = torch::empty({b, h}, dy.options());
    PerProcessTanhLayerBackward(hidden.data_ptr<float>(), pooled.data_ptr<float>(), dy.data_ptr<float>(),
                                dpool.data_ptr<float>(), b, static_cast<int>(m), static_cast<int>(h),
                                dz.data_ptr<float>(), dsum.data_ptr<float>());
    return LayerGradients(ctx, own, context, weight, dz, dsum);
  }
};

// linear([own_i, context]) for every process i, as PerProcessTanhLayerFunction without the tanh
// and the pool: the actor's output layer.
class PerProcessLinearFunction : public torch::autograd::Function<PerProcessLinearFunction> {
 public:
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& own_in, const torch::Tensor& context,
                               const torch::Tensor& weight, const torch::Tensor& bias) {
    const torch::Tensor own = own_in.contiguous();
    const int64_t b = own.size(0), m = own.size(1), h = weight.size(0);
    const torch::Tensor out = PerProcessProducts(own, context, weight, bias, false);
    ctx->save_for_backward({own, context, weight});
    return out.view({b, m, h});
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &own = saved[0], &context = saved[1], &weight = saved[2];
    const int64_t b = own.size(0), m = own.size(1), h = weight.size(0);
    const torch::Tensor dz = grad_outputs[0].contiguous().view({b * m, h});
    return LayerGradients(ctx, own, context, weight, dz, dz.view({b, m, h}).sum(1));
  }
};

void CheckLayerInputs(const char* what, const torch::Tensor& own, const torch::Tensor& context,
                      const torch::Tensor& weight, const torch::Tensor& bias) {
  TORCH_CHECK(own.dim() == 3 && own.size(1) > 0 && context.dim() == 2 && weight.dim() == 2 && bias.dim() == 1 &&
                  own.size(0) == context.size(0) && weight.size(1) == own.size(2) + context.size(1) &&
                  bias.size(0) == weight.size(0),
              what, ": the shapes do not fit: own ", own.sizes(), ", context ", context.sizes(), ", weight ",
              weight.sizes(), ", bias ", bias.sizes());
  TORCH_CHECK(own.scalar_type() == torch::kFloat32 && context.scalar_type() == torch::kFloat32 &&
                  weight.scalar_type() == torch::kFloat32 && bias.scalar_type() == torch::kFloat32,
              what, ": float32 only, got own ", own.scalar_type(), ", context ", context.scalar_type(), ", weight ",
              weight.scalar_type(), ", bias ", bias.scalar_type());
}

// d h' -> d gates_input, d gates_hidden, d h from the forward pass's gates (r, z, n), gh and h.
MARLA_VECTOR_CLONES
void GruCellBackward(const float* __restrict dy, const float* __restrict gates, const float* __restrict gh,
                     const float* __restrict h, int64_t rows, int64_t units, float* __restrict d_gi,
                     float* __restrict d_gh, float* __restrict d_h) {
  for (int64_t r = 0; r < rows; ++r) {
    const int64_t row = r * units, row3 = 3 * r * units;
    for (int64_t u = 0; u < units; ++u) {
      const float reset = gates[row3 + u], update = gates[row3 + units + u], candidate = gates[row3 + 2 * units + u];
      const float g = dy[row + u];
      const float d_candidate = g * (1.0f - update) * (1.0f - candidate * candidate);
      const float d_reset = d_candidate * gh[row3 + 2 * units + u] * reset * (1.0f - reset);
      const float d_update = g * (h[row + u] - candidate) * update * (1.0f - update);
      d_gi[row3 + u] = d_gh[row3 + u] = d_reset;
      d_gi[row3 + units + u] = d_gh[row3 + units + u] = d_update;
      d_gi[row3 + 2 * units + u] = d_candidate;
      d_gh[row3 + 2 * units + u] = d_candidate * reset;
      d_h[row + u] = g * update;
    }
  }
}

// The forward pass is the Eigen actor's kernel (GruStep), which also keeps the gates for the
// backward pass.
class GruCellFunction : public torch::autograd::Function<GruCellFunction> {
 public:
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& gates_input_in,
                               const torch::Tensor& gates_hidden_in, const torch::Tensor& h_in) {
    const torch::Tensor gi = gates_input_in.contiguous(), gh = gates_hidden_in.contiguous(), h = h_in.contiguous();
    torch::Tensor state = h.clone(), out = torch::empty_like(h), gates = torch::empty_like(gi);
    GruStep(gi.data_ptr<float>(), gh.data_ptr<float>(), h.size(0), static_cast<int>(h.size(1)), state.data_ptr<float>(),
            out.data_ptr<float>(), gates.data_ptr<float>());
    ctx->save_for_backward({gates, gh, h});
    return out;
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &gates = saved[0], &gh = saved[1], &h = saved[2];
    const torch::Tensor dy = grad_outputs[0].contiguous();
    torch::Tensor d_gi = torch::empty_like(gates), d_gh = torch::empty_like(gh), d_h = torch::empty_like(h);
    GruCellBackward(dy.data_ptr<float>(), gates.data_ptr<float>(), gh.data_ptr<float>(), h.data_ptr<float>(), h.size(0),
                    h.size(1), d_gi.data_ptr<float>(), d_gh.data_ptr<float>(), d_h.data_ptr<float>());
    return {d_gi, d_gh, d_h};
  }
};

}  // namespace

torch::Tensor GruCell(const torch::Tensor& gates_input, const torch::Tensor& gates_hidden, const torch::Tensor& h) {
  TORCH_CHECK(h.dim() == 2 && gates_input.dim() == 2 && gates_hidden.dim() == 2 && h.size(0) > 0 &&
                  gates_input.size(0) == h.size(0) && gates_hidden.size(0) == h.size(0) &&
                  gates_input.size(1) == 3 * h.size(1) && gates_hidden.size(1) == 3 * h.size(1),
              "GruCell: the shapes do not fit: gates_input ", gates_input.sizes(), ", gates_hidden ",
              gates_hidden.sizes(), ", h ", h.sizes());
  TORCH_CHECK(h.scalar_type() == torch::kFloat32 && gates_input.scalar_type() == torch::kFloat32 &&
                  gates_hidden.scalar_type() == torch::kFloat32,
              "GruCell: float32 only");
  return GruCellFunction::apply(gates_input, gates_hidden, h);
}

torch::Tensor Tanh(const torch::Tensor& x) {
  TORCH_CHECK(x.scalar_type() == torch::kFloat32, "Tanh: float32 only, got ", x.scalar_type());
  return TanhFunction::apply(x);
}

torch::Tensor DenseTanh(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias) {
  TORCH_CHECK(x.dim() == 2 && weight.dim() == 2 && bias.dim() == 1 && weight.size(1) == x.size(1) &&
                  bias.size(0) == weight.size(0) && x.size(0) > 0,
              "DenseTanh: the shapes do not fit: x ", x.sizes(), ", weight ", weight.sizes(), ", bias ", bias.sizes());
  TORCH_CHECK(x.scalar_type() == torch::kFloat32 && weight.scalar_type() == torch::kFloat32 &&
                  bias.scalar_type() == torch::kFloat32,
              "DenseTanh: float32 only");
  return DenseTanhFunction::apply(x, weight, bias);
}

torch::Tensor PerProcessLinear(const torch::Tensor& own, const torch::Tensor& context, const torch::Tensor& weight,
                               const torch::Tensor& bias) {
  CheckLayerInputs("PerProcessLinear", own, context, weight, bias);
  return PerProcessLinearFunction::apply(own, context, weight, bias);
}

PerProcessLayerOutput PerProcessTanhLayer(const torch::Tensor& own, const torch::Tensor& context,
                                          const torch::Tensor& weight, const torch::Tensor& bias) {
  CheckLayerInputs("PerProcessTanhLayer", own, context, weight, bias);
  const variable_list out = PerProcessTanhLayerFunction::apply(own, context, weight, bias);
  return {out[0], out[1]};
}

}  // namespace marla
