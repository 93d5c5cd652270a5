#include "learner/fused_ops.h"

#include <Eigen/Core>
#include <cstdint>

namespace marla {
namespace {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;
using RowMap = Eigen::Map<Eigen::ArrayXf>;
using ConstRowMap = Eigen::Map<const Eigen::ArrayXf>;

// own [B, M, W] (contiguous) · weight[:, :W]ᵀ + (context · weight[:, W:]ᵀ + bias) per sample:
// [B * M, H], contiguous.
torch::Tensor PerProcessProducts(const torch::Tensor& own, const torch::Tensor& context, const torch::Tensor& weight,
                                 const torch::Tensor& bias) {
  const int64_t b = own.size(0), m = own.size(1), w = own.size(2), h = weight.size(0);
  const torch::Tensor per_sample = torch::addmm(bias, context, weight.slice(1, w).t()).contiguous();  // [B, H]
  torch::Tensor out = torch::mm(own.view({b * m, w}), weight.slice(1, 0, w).t()).contiguous();
  float* o = out.data_ptr<float>();
  const float* add = per_sample.data_ptr<float>();
  for (int64_t s = 0; s < b; ++s) {
    const ConstRowMap term(add + s * h, h);
    for (int64_t i = 0; i < m; ++i) RowMap(o + (s * m + i) * h, h) += term;
  }
  return out;
}

// The inputs' gradients of a per-process layer from dz = dL/d(pre-activation) [B * M, H] and
// its sum over the processes dsum [B, H].
variable_list LayerGradients(AutogradContext* ctx, const torch::Tensor& own, const torch::Tensor& context,
                             const torch::Tensor& weight, const torch::Tensor& dz, const torch::Tensor& dsum) {
  const int64_t b = own.size(0), m = own.size(1), w = own.size(2);
  const torch::Tensor d_weight = torch::cat({torch::mm(dz.t(), own.view({b * m, w})), torch::mm(dsum.t(), context)}, 1);
  torch::Tensor d_own, d_context;
  if (ctx->needs_input_grad(0)) d_own = torch::mm(dz, weight.slice(1, 0, w)).view({b, m, w});
  if (ctx->needs_input_grad(1)) d_context = torch::mm(dsum, weight.slice(1, w));
  return {d_own, d_context, d_weight, dsum.sum(0)};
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

class PerProcessTanhLayerFunction : public torch::autograd::Function<PerProcessTanhLayerFunction> {
 public:
  static variable_list forward(AutogradContext* ctx, const torch::Tensor& own_in, const torch::Tensor& context,
                               const torch::Tensor& weight, const torch::Tensor& bias) {
    const torch::Tensor own = own_in.contiguous();
    const int64_t b = own.size(0), m = own.size(1), h = weight.size(0);
    const torch::Tensor hidden = PerProcessProducts(own, context, weight, bias).view({b, m, h});
    torch::Tensor pooled = torch::empty({b, 2 * h}, own.options());
    // The first process attaining each unit's max, as floats so that the select vectorizes
    // (which process is largest is unpredictable: a branch would mispredict half the time).
    torch::Tensor argmax = torch::empty({b, h}, own.options());
    float *out = hidden.data_ptr<float>(), *pool = pooled.data_ptr<float>(), *arg = argmax.data_ptr<float>();
    for (int64_t s = 0; s < b; ++s) {
      RowMap mean(pool + s * 2 * h, h), top(pool + s * 2 * h + h, h), where(arg + s * h, h);
      for (int64_t i = 0; i < m; ++i) {
        RowMap r(out + (s * m + i) * h, h);
        r = r.tanh();
        if (i == 0) {
          mean = r;
          top = r;
          where.setZero();
        } else {
          mean += r;
          where = (r > top).select(static_cast<float>(i), where);
          top = top.max(r);
        }
      }
      mean /= static_cast<float>(m);
    }
    ctx->save_for_backward({own, context, weight, hidden});
    ctx->saved_data["argmax"] = argmax;
    return {hidden, pooled};
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &own = saved[0], &context = saved[1], &weight = saved[2], &hidden = saved[3];
    const torch::Tensor argmax = ctx->saved_data["argmax"].toTensor();
    const int64_t b = own.size(0), m = own.size(1), h = weight.size(0);
    const torch::Tensor dy = grad_outputs[0].contiguous(), dpool = grad_outputs[1].contiguous();
    // dz = (dhidden + the pool's share of dpooled) * tanh', and its sum over the processes.
    torch::Tensor dz = torch::empty({b * m, h}, dy.options());
    torch::Tensor dsum = torch::empty({b, h}, dy.options());
    const float *g = dy.data_ptr<float>(), *gp = dpool.data_ptr<float>(), *y = hidden.data_ptr<float>();
    const float* arg = argmax.data_ptr<float>();
    float *dzp = dz.data_ptr<float>(), *sum = dsum.data_ptr<float>();
    Eigen::ArrayXf share(h);
    for (int64_t s = 0; s < b; ++s) {
      share = ConstRowMap(gp + s * 2 * h, h) / static_cast<float>(m);
      RowMap total(sum + s * h, h);
      total.setZero();
      for (int64_t i = 0; i < m; ++i) {
        const int64_t r = (s * m + i) * h;
        const ConstRowMap yr(y + r, h);
        RowMap dr(dzp + r, h);
        dr = (ConstRowMap(g + r, h) + share) * (1.0f - yr * yr);
        total += dr;
      }
      const float* gmax = gp + s * 2 * h + h;
      for (int64_t u = 0; u < h; ++u) {
        const int64_t at = (s * m + static_cast<int64_t>(arg[s * h + u])) * h + u;
        const float d = gmax[u] * (1.0f - y[at] * y[at]);
        dzp[at] += d;
        sum[s * h + u] += d;
      }
    }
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
    const torch::Tensor out = PerProcessProducts(own, context, weight, bias);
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

}  // namespace

torch::Tensor Tanh(const torch::Tensor& x) {
  TORCH_CHECK(x.scalar_type() == torch::kFloat32, "Tanh: float32 only, got ", x.scalar_type());
  return TanhFunction::apply(x);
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
