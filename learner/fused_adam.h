// One clipped Adam step over all of an optimizer's parameters in a single pass each (internal to
// learner/: includes LibTorch). Why it exists: in the PPO update of the default actor each
// minibatch's torch::nn::utils::clip_grad_norm_ and torch::optim::Adam::step made about 150
// LibTorch calls over 14 small tensors (a few microseconds each, whatever their size), a fifth
// of the update (docs/performance.md). A test holds it to those two calls.
#ifndef MARLA_LEARNER_FUSED_ADAM_H_
#define MARLA_LEARNER_FUSED_ADAM_H_

#include <torch/torch.h>

namespace marla {

// What clip_grad_norm_(params, max_norm) followed by optimizer.step() computes, for an Adam
// without weight decay or amsgrad (an std::invalid_argument otherwise): the total L2 norm of the
// gradients is returned, and when it is finite the gradients are scaled by
// min(1, max_norm / (norm + 1e-6)) and one Adam step is taken with the optimizer's own state
// (its step counts and moments, created as Adam creates them, so torch::save of the optimizer
// and a later torch::optim::Adam::step carry on from it). A non-finite norm changes nothing. In
// both cases every gradient is set to zero afterwards, ready for the next backward pass.
// max_norm = infinity measures the norm without clipping. Float32, contiguous parameters and
// gradients only; parameters without a gradient are skipped, as Adam skips them.
double ClippedAdamStep(torch::optim::Adam& optimizer, double max_norm);

}  // namespace marla

#endif  // MARLA_LEARNER_FUSED_ADAM_H_
