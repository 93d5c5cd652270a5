// A seeded random actor for tests that need a policy with varied actions but no training: one
// linear layer (an MLP without hidden layers) on the observation.
#ifndef MARLA_TESTS_RANDOM_ACTOR_H_
#define MARLA_TESTS_RANDOM_ACTOR_H_

#include <cstdint>
#include <vector>

#include "env/env_spec.h"
#include "env/rng.h"
#include "marla/policy.pb.h"

namespace marla::testing {

// Weights uniform in [-scale / 2, scale / 2) drawn from `seed`; biases 0 but the stop action's,
// `stop_bias` (negative: episodes of a few dozen steps, not one).
inline ActorWeights RandomLinearActor(const EnvSpec& spec, uint64_t seed, double scale, float stop_bias) {
  ActorWeights w;
  w.set_observation_size(spec.observation_size());
  w.set_num_actions(spec.num_actions());
  w.set_kind(MLP);
  DenseLayer* layer = w.add_layer();
  layer->set_inputs(spec.observation_size());
  layer->set_outputs(spec.num_actions());
  layer->set_activation(DenseLayer::LINEAR);
  Rng rng(seed);
  std::vector<float> weight(static_cast<size_t>(spec.observation_size()) * spec.num_actions());
  for (float& x : weight) x = static_cast<float>(scale * (rng.Uniform() - 0.5));
  std::vector<float> bias(spec.num_actions(), 0.0f);
  for (int symbol = 0; symbol < spec.learned_symbols(); ++symbol) {
    bias[symbol * spec.base_actions() + spec.stop_action()] = stop_bias;  // each symbol's stop
  }
  layer->set_weight(weight.data(), weight.size() * sizeof(float));
  layer->set_bias(bias.data(), bias.size() * sizeof(float));
  return w;
}

}  // namespace marla::testing

#endif  // MARLA_TESTS_RANDOM_ACTOR_H_
