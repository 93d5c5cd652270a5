// ClippedAdamStep against what it replaces: clip_grad_norm_ then torch::optim::Adam::step, over
// several steps, with the norm clipped and not, with a parameter that never gets a gradient, and
// a save and load of the optimizer in between.
#include "learner/fused_adam.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <limits>
#include <sstream>
#include <vector>

namespace marla {
namespace {

std::vector<torch::Tensor> MakeParameters() {
  torch::manual_seed(21);
  return {torch::randn({32, 17}).requires_grad_(), torch::randn({32}).requires_grad_(),
          torch::randn({2, 96}).requires_grad_(), torch::randn({5}).requires_grad_()};
}

std::vector<torch::Tensor> Copies(const std::vector<torch::Tensor>& params) {
  std::vector<torch::Tensor> out;
  for (const auto& p : params) out.push_back(p.detach().clone().requires_grad_());
  return out;
}

// A loss whose gradient differs from step to step; the last parameter is left out of it.
void Backward(const std::vector<torch::Tensor>& params, int step, double scale) {
  torch::manual_seed(100 + step);
  torch::Tensor loss = torch::zeros({});
  for (size_t i = 0; i + 1 < params.size(); ++i)
    loss = loss + (params[i].tanh() * torch::randn(params[i].sizes())).sum();
  (loss * scale).backward();
}

double LargestDifference(const std::vector<torch::Tensor>& a, const std::vector<torch::Tensor>& b) {
  double worst = 0;
  for (size_t i = 0; i < a.size(); ++i) worst = std::max(worst, (a[i] - b[i]).abs().max().item<double>());
  return worst;
}

void ExpectSameAsTorch(double max_norm, double scale) {
  const auto reference = MakeParameters();
  const auto fused = Copies(reference);
  const auto options = torch::optim::AdamOptions(3e-3);
  torch::optim::Adam reference_adam(reference, options);
  auto fused_adam = std::make_unique<torch::optim::Adam>(fused, options);
  for (int step = 0; step < 8; ++step) {
    reference_adam.zero_grad();
    Backward(reference, step, scale);
    const double want = torch::nn::utils::clip_grad_norm_(reference, max_norm);
    reference_adam.step();
    Backward(fused, step, scale);
    const double got = ClippedAdamStep(*fused_adam, max_norm);
    EXPECT_NEAR(got, want, 1e-5 * want) << "step " << step;
    EXPECT_LE(LargestDifference(fused, reference), 1e-5) << "step " << step;
    for (const auto& p : fused) {
      if (p.grad().defined()) {
        EXPECT_EQ(p.grad().abs().max().item<float>(), 0.0f) << "gradients left after a step";
      }
    }
    if (step == 3) {  // the state survives a save and a load into a fresh optimizer
      std::stringstream saved;
      torch::save(*fused_adam, saved);
      fused_adam = std::make_unique<torch::optim::Adam>(fused, options);
      torch::load(*fused_adam, saved);
    }
  }
  // And torch's own step carries on from the fused one's state.
  reference_adam.zero_grad();
  Backward(reference, 8, scale);
  torch::nn::utils::clip_grad_norm_(reference, max_norm);
  reference_adam.step();
  fused_adam->zero_grad();
  Backward(fused, 8, scale);
  torch::nn::utils::clip_grad_norm_(fused, max_norm);
  fused_adam->step();
  EXPECT_LE(LargestDifference(fused, reference), 1e-5);
  EXPECT_FALSE(fused.back().grad().defined()) << "a parameter outside the loss got a gradient";
  EXPECT_EQ((fused.back() - reference.back()).abs().max().item<float>(), 0.0f) << "it moved";
}

TEST(FusedAdamTest, ClippedStepsMatchClipGradNormThenAdam) { ExpectSameAsTorch(0.5, 1.0); }

TEST(FusedAdamTest, UnclippedStepsMatchAdam) { ExpectSameAsTorch(std::numeric_limits<double>::infinity(), 1e-3); }

TEST(FusedAdamTest, ANonFiniteGradientChangesNothingAndIsZeroed) {
  const auto params = MakeParameters();
  torch::optim::Adam adam(params, torch::optim::AdamOptions(1e-3));
  Backward(params, 0, 1.0);
  ClippedAdamStep(adam, 0.5);
  const auto before = Copies(params);
  Backward(params, 1, std::numeric_limits<double>::quiet_NaN());
  EXPECT_FALSE(std::isfinite(ClippedAdamStep(adam, 0.5)));
  EXPECT_EQ(LargestDifference(params, before), 0.0);
  EXPECT_EQ(params[0].grad().abs().max().item<float>(), 0.0f);
}

TEST(FusedAdamTest, WeightDecayIsRefused) {
  const auto params = MakeParameters();
  torch::optim::Adam adam(params, torch::optim::AdamOptions(1e-3).weight_decay(0.1));
  Backward(params, 0, 1.0);
  EXPECT_THROW(ClippedAdamStep(adam, 0.5), std::invalid_argument);
}

}  // namespace
}  // namespace marla
