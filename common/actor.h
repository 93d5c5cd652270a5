// ActorNetwork: the shared actor (observation -> logits) evaluated with Eigen, batched, with no
// LibTorch dependency, so rollout workers and deployed agents stay light.
//
// FromProto checks everything a weights message could get wrong (layer chaining, byte sizes,
// finite values, limits) and throws WeightsError naming the problem; a network that was built
// is always safe to evaluate.
#ifndef MARLA_COMMON_ACTOR_H_
#define MARLA_COMMON_ACTOR_H_

#include <Eigen/Core>
#include <cstdint>
#include <stdexcept>
#include <vector>

#include "marla/policy.pb.h"

namespace marla {

class WeightsError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

inline constexpr int kMaxLayerWidth = 8192;
inline constexpr int kMaxLayers = 16;

class ActorNetwork {
 public:
  using RowMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

  static ActorNetwork FromProto(const ActorWeights& weights);

  int observation_size() const { return observation_size_; }
  int num_actions() const { return num_actions_; }
  uint64_t policy_version() const { return policy_version_; }

  // obs: batch rows of observation_size() floats (row-major). Writes batch x num_actions()
  // logits into `logits` (resized as needed; reuse it to avoid allocation).
  void Logits(const float* obs, int batch, RowMatrix& logits) const;

 private:
  struct Layer {
    RowMatrix weight;  // outputs x inputs
    Eigen::RowVectorXf bias;
    bool tanh;
  };
  int observation_size_ = 0, num_actions_ = 0;
  uint64_t policy_version_ = 0;
  std::vector<Layer> layers_;
  mutable RowMatrix scratch_a_, scratch_b_;
};

// Builds the message from row-major float arrays (used by the learner's export and tests).
DenseLayer MakeDenseLayer(int inputs, int outputs, const float* weight, const float* bias,
                          DenseLayer::Activation activation);

}  // namespace marla

#endif  // MARLA_COMMON_ACTOR_H_
