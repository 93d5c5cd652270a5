// Fused autograd functions for the actor and critic (internal to learner/: includes LibTorch).
// Each computes what the plain tensor expressions in its comment compute, in one pass forward
// and one backward instead of one per small op, and with Eigen's tanh (the one the Eigen actor,
// policies/actor.h, acts with), about twice as fast here as LibTorch's. Why they exist: in the PPO
// update of the default actor the time went to these element-wise passes, not to the matrix
// products (docs/performance.md). A test holds values and gradients to the plain expressions.
#ifndef MARLA_LEARNER_FUSED_OPS_H_
#define MARLA_LEARNER_FUSED_OPS_H_

#include <torch/torch.h>

namespace marla {

// tanh(x), element-wise, any shape; the gradient is dy * (1 - tanh(x)^2).
torch::Tensor Tanh(const torch::Tensor& x);

// tanh(x · weightᵀ + bias): x [B, I], weight [O, I], bias [O] -> [B, O]. A Linear layer and its
// tanh in one pass each way: the critic's hidden layers and the MLP actor's.
torch::Tensor DenseTanh(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias);

// own_i · weight[:, :W]ᵀ + context · weight[:, W:]ᵀ + bias for every process i: own [B, M, W],
// context [B, C], weight [H, W + C], bias [H] -> [B, M, H]. The actor's output layer.
torch::Tensor PerProcessLinear(const torch::Tensor& own, const torch::Tensor& context, const torch::Tensor& weight,
                               const torch::Tensor& bias);

struct PerProcessLayerOutput {
  torch::Tensor hidden;  // [B, M, H]: tanh(own_i · weight[:, :W]ᵀ + context · weight[:, W:]ᵀ + bias)
  torch::Tensor pooled;  // [B, 2H]: [mean_i hidden_i, max_i hidden_i], the next layer's context
};

// One hidden layer of the equivariant actor for every process i at once: own [B, M, W], context
// [B, C], weight [H, W + C] (the layer's inputs are [own_i, context]), bias [H]. The context
// term is computed once per sample, not once per process. The max passes its gradient to the
// first process attaining it, where torch::amax splits it among ties; the weights' gradients
// are the same, since processes that tie on every unit have identical inputs.
PerProcessLayerOutput PerProcessTanhLayer(const torch::Tensor& own, const torch::Tensor& context,
                                          const torch::Tensor& weight, const torch::Tensor& bias);

// The recurrent actor's GRU cell (policies/dense_kernels.h GruStep, the Eigen actor's kernel):
// gates_input, gates_hidden [N, 3H] (reset, update, new), h [N, H] -> h' = n + z (h - n), with
// r = σ(Ir + Hr), z = σ(Iz + Hz), n = tanh(In + r Hn).
torch::Tensor GruCell(const torch::Tensor& gates_input, const torch::Tensor& gates_hidden, const torch::Tensor& h);

}  // namespace marla

#endif  // MARLA_LEARNER_FUSED_OPS_H_
