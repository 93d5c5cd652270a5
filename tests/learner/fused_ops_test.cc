// The fused autograd functions against the plain tensor expressions they replace: values and
// gradients, and the max's gradient when processes tie.
#include "learner/fused_ops.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <vector>

namespace marla {
namespace {

void ExpectClose(const torch::Tensor& got, const torch::Tensor& want, double tolerance, const char* what) {
  ASSERT_TRUE(got.defined()) << what;
  ASSERT_EQ(got.sizes(), want.sizes()) << what;
  const double error = (got - want).abs().max().item<double>();
  EXPECT_LE(error, tolerance) << what << ": largest difference " << error;
}

struct LayerInputs {
  torch::Tensor own, context, weight, bias;
};

LayerInputs RandomLayer(int64_t b, int64_t m, int64_t w, int64_t c, int64_t h) {
  torch::manual_seed(11);
  return {torch::randn({b, m, w}).requires_grad_(), torch::randn({b, c}).requires_grad_(),
          (torch::randn({h, w + c}) * 0.5).requires_grad_(), torch::randn({h}).requires_grad_()};
}

// The expressions of the equivariant actor before fusion.
std::vector<torch::Tensor> PlainLayer(const LayerInputs& in) {
  const int64_t w = in.own.size(2);
  const auto per_sample = torch::addmm(in.bias, in.context, in.weight.slice(1, w).t());
  const auto hidden = torch::tanh(torch::matmul(in.own, in.weight.slice(1, 0, w).t()) + per_sample.unsqueeze(1));
  return {hidden, torch::cat({hidden.mean(1), hidden.amax(1)}, 1)};
}

// Gradients of a random linear function of (hidden, pooled) with respect to every input.
std::vector<torch::Tensor> Gradients(const LayerInputs& in, const torch::Tensor& hidden, const torch::Tensor& pooled) {
  torch::manual_seed(12);
  const auto loss = (hidden * torch::randn(hidden.sizes())).sum() + (pooled * torch::randn(pooled.sizes())).sum();
  return torch::autograd::grad({loss}, {in.own, in.context, in.weight, in.bias});
}

TEST(FusedOpsTest, TanhMatchesLibTorchInValueAndGradient) {
  const auto x = torch::linspace(-12.0, 12.0, 2001).reshape({3, 667}).requires_grad_();
  const auto upstream = torch::randn({3, 667});
  const auto fused = Tanh(x);
  const auto plain = torch::tanh(x);
  ExpectClose(fused, plain, 1e-6, "tanh");
  const auto g_fused = torch::autograd::grad({(fused * upstream).sum()}, {x})[0];
  const auto g_plain = torch::autograd::grad({(plain * upstream).sum()}, {x})[0];
  ExpectClose(g_fused, g_plain, 1e-5, "d tanh");
}

TEST(FusedOpsTest, GruCellMatchesTheGruEquationsInValueAndGradient) {
  torch::manual_seed(14);
  for (const int64_t units : {32, 5}) {  // the default width, and one the kernels have no case for
    const auto gi = (torch::randn({70, 3 * units}) * 2).requires_grad_();
    const auto gh = (torch::randn({70, 3 * units}) * 2).requires_grad_();
    const auto h = torch::randn({70, units}).tanh().requires_grad_();
    const auto fused = GruCell(gi, gh, h);
    const auto i = gi.chunk(3, 1), k = gh.chunk(3, 1);
    const auto reset = torch::sigmoid(i[0] + k[0]), update = torch::sigmoid(i[1] + k[1]);
    const auto candidate = torch::tanh(i[2] + reset * k[2]);
    const auto plain = (1 - update) * candidate + update * h;
    ExpectClose(fused, plain, 1e-5, "value");
    const auto upstream = torch::randn(plain.sizes());
    const auto g_fused = torch::autograd::grad({(fused * upstream).sum()}, {gi, gh, h});
    const auto g_plain = torch::autograd::grad({(plain * upstream).sum()}, {gi, gh, h});
    ExpectClose(g_fused[0], g_plain[0], 1e-5, "d gates_input");
    ExpectClose(g_fused[1], g_plain[1], 1e-5, "d gates_hidden");
    ExpectClose(g_fused[2], g_plain[2], 1e-5, "d h");
  }
}

TEST(FusedOpsTest, DenseTanhMatchesLinearThenTanhInValueAndGradient) {
  torch::manual_seed(13);
  for (const int64_t outputs : {64, 7}) {  // a width with a kernel of its own, and one without
    const auto x = torch::randn({300, 45}).requires_grad_();
    const auto weight = (torch::randn({outputs, 45}) * 0.3).requires_grad_();
    const auto bias = torch::randn({outputs}).requires_grad_();
    const auto fused = DenseTanh(x, weight, bias);
    const auto plain = torch::tanh(torch::addmm(bias, x, weight.t()));
    ExpectClose(fused, plain, 1e-5, "value");
    const auto upstream = torch::randn(plain.sizes());
    const auto g_fused = torch::autograd::grad({(fused * upstream).sum()}, {x, weight, bias});
    const auto g_plain = torch::autograd::grad({(plain * upstream).sum()}, {x, weight, bias});
    ExpectClose(g_fused[0], g_plain[0], 1e-4, "d x");
    ExpectClose(g_fused[1], g_plain[1], 1e-4, "d weight");
    ExpectClose(g_fused[2], g_plain[2], 1e-4, "d bias");
  }
  EXPECT_THROW(DenseTanh(torch::randn({3, 4}), torch::randn({5, 6}), torch::randn({5})), c10::Error);
}

TEST(FusedOpsTest, PerProcessLayerMatchesThePlainExpressions) {
  const LayerInputs in = RandomLayer(/*b=*/37, /*m=*/7, /*w=*/5, /*c=*/9, /*h=*/6);
  const PerProcessLayerOutput fused = PerProcessTanhLayer(in.own, in.context, in.weight, in.bias);
  const std::vector<torch::Tensor> plain = PlainLayer(in);
  ExpectClose(fused.hidden, plain[0], 1e-6, "hidden");
  ExpectClose(fused.pooled, plain[1], 1e-6, "pooled");
  const auto g_fused = Gradients(in, fused.hidden, fused.pooled);
  const auto g_plain = Gradients(in, plain[0], plain[1]);
  const char* names[] = {"d own", "d context", "d weight", "d bias"};
  for (size_t i = 0; i < g_plain.size(); ++i) ExpectClose(g_fused[i], g_plain[i], 1e-4, names[i]);
}

TEST(FusedOpsTest, PerProcessLinearMatchesThePlainExpression) {
  const LayerInputs in = RandomLayer(/*b=*/19, /*m=*/6, /*w=*/7, /*c=*/5, /*h=*/2);
  const int64_t w = in.own.size(2);
  const auto plain = torch::matmul(in.own, in.weight.slice(1, 0, w).t()) +
                     torch::addmm(in.bias, in.context, in.weight.slice(1, w).t()).unsqueeze(1);
  const auto fused = PerProcessLinear(in.own, in.context, in.weight, in.bias);
  ExpectClose(fused, plain, 1e-5, "output");
  torch::manual_seed(13);
  const auto upstream = torch::randn(plain.sizes());
  const auto g_fused = torch::autograd::grad({(fused * upstream).sum()}, {in.own, in.context, in.weight, in.bias});
  const auto g_plain = torch::autograd::grad({(plain * upstream).sum()}, {in.own, in.context, in.weight, in.bias});
  const char* names[] = {"d own", "d context", "d weight", "d bias"};
  for (size_t i = 0; i < g_plain.size(); ++i) ExpectClose(g_fused[i], g_plain[i], 1e-4, names[i]);
}

TEST(FusedOpsTest, InputsThatNeedNoGradientGetNone) {
  LayerInputs in = RandomLayer(5, 4, 3, 2, 3);
  in.own = in.own.detach();
  const PerProcessLayerOutput out = PerProcessTanhLayer(in.own, in.context, in.weight, in.bias);
  const auto grads = torch::autograd::grad({out.pooled.sum()}, {in.context, in.weight, in.bias});
  ASSERT_EQ(grads.size(), 3u);
  for (const auto& g : grads) EXPECT_TRUE(g.defined());
}

// Processes with identical inputs tie on every unit. torch::amax splits the max's gradient
// among them, the fused layer gives it to the first: the weights' gradients are the same, and
// so is the tied processes' summed input gradient.
TEST(FusedOpsTest, TiedProcessesGiveTheSameWeightGradients) {
  LayerInputs in = RandomLayer(23, 6, 4, 5, 8);
  {
    torch::NoGradGuard no_grad;
    in.own.select(1, 4).copy_(in.own.select(1, 1));
    in.own.select(1, 5).copy_(in.own.select(1, 1));
  }
  const PerProcessLayerOutput fused = PerProcessTanhLayer(in.own, in.context, in.weight, in.bias);
  const std::vector<torch::Tensor> plain = PlainLayer(in);
  const auto g_fused = Gradients(in, fused.hidden, fused.pooled);
  const auto g_plain = Gradients(in, plain[0], plain[1]);
  ExpectClose(g_fused[1], g_plain[1], 1e-4, "d context");
  ExpectClose(g_fused[2], g_plain[2], 1e-4, "d weight");
  ExpectClose(g_fused[3], g_plain[3], 1e-4, "d bias");
  auto tied_sum = [](const torch::Tensor& g) { return g.select(1, 1) + g.select(1, 4) + g.select(1, 5); };
  ExpectClose(tied_sum(g_fused[0]), tied_sum(g_plain[0]), 1e-4, "d own, summed over the tied processes");
  ExpectClose(g_fused[0].select(1, 0), g_plain[0].select(1, 0), 1e-4, "d own of an untied process");
}

TEST(FusedOpsTest, MisshapenInputsAreRefused) {
  const LayerInputs in = RandomLayer(4, 3, 2, 2, 3);
  EXPECT_THROW(PerProcessTanhLayer(in.own, in.context, in.weight.slice(1, 1), in.bias), c10::Error);
  EXPECT_THROW(PerProcessTanhLayer(in.own, in.context.slice(0, 1), in.weight, in.bias), c10::Error);
  EXPECT_THROW(PerProcessLinear(in.own.select(1, 0), in.context, in.weight, in.bias), c10::Error);
  EXPECT_THROW(Tanh(torch::ones({3}, torch::kFloat64)), c10::Error);
}

}  // namespace
}  // namespace marla
