// Seeded random actors for tests that need a policy with varied actions but no training: one
// linear layer (an MLP without hidden layers) on the observation, or a small recurrent one.
#ifndef MARLA_TESTS_RANDOM_ACTOR_H_
#define MARLA_TESTS_RANDOM_ACTOR_H_

#include <cstdint>
#include <vector>

#include "env/env_spec.h"
#include "env/rng.h"
#include "marla/policy.pb.h"
#include "policies/actor.h"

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

// A RECURRENT_EQUIVARIANT actor of `units` per-process units, one hidden layer, weights uniform
// in [-scale / 2, scale / 2): its actions depend on the episode so far, not only on the
// observation. The declare (LEARNED) or stop logit has bias `stop_bias`. Under LEARNED_SYMBOLS
// it chooses symbols, those that name a process (MessageProcessKinds) from the per-process head.
inline ActorWeights RandomRecurrentActor(const EnvSpec& spec, uint64_t seed, double scale, float stop_bias,
                                         int units = 8) {
  Rng rng(seed);
  auto layer = [&](int inputs, int outputs, bool tanh, std::vector<float> bias) {
    std::vector<float> weight(static_cast<size_t>(inputs) * outputs);
    for (float& x : weight) x = static_cast<float>(scale * (rng.Uniform() - 0.5));
    if (bias.empty()) {
      bias.resize(outputs);
      for (float& x : bias) x = static_cast<float>(scale * (rng.Uniform() - 0.5));
    }
    return MakeDenseLayer(inputs, outputs, weight.data(), bias.data(), tanh ? DenseLayer::TANH : DenseLayer::LINEAR);
  };
  const bool symbols = spec.messages == LEARNED_SYMBOLS;
  const int peers = spec.messages == NONE || symbols ? 0 : spec.num_agents - 1;
  const bool counts = spec.messages == LAST_ACTION && spec.peer_sample_counts;
  const bool evidence = spec.observes_peer_evidence();
  const bool learned = spec.base_actions() == 2 * spec.num_processes;
  const int m = spec.num_processes, s = spec.learned_symbols(), kinds = symbols ? MessageProcessKinds(s, m) : 0;
  const int sets = symbols && spec.peer_sample_counts ? 2 : 1;  // one-hot, then counts
  const int senders = symbols ? spec.num_agents - 1 : 0, symbol_inputs = senders * sets * (s - kinds * m);
  ActorWeights w;
  w.set_observation_size(spec.observation_size());
  w.set_num_actions(spec.num_actions());
  w.set_kind(RECURRENT_EQUIVARIANT);
  w.set_num_processes(spec.num_processes);
  if (spec.peer_sample_counts) w.set_peer_sample_counts(true);
  if (evidence) w.set_peer_evidence(true);
  if (spec.own_last_sample) w.set_own_last_sample(true);
  *w.add_layer() = layer(
      EquivariantFirstLayerInputs(peers, counts, evidence, symbol_inputs, senders * sets * kinds, spec.own_last_sample),
      units, true, {});
  std::vector<float> head_bias = learned ? std::vector<float>{0.0f, stop_bias} : std::vector<float>{0.0f};
  head_bias.resize(head_bias.size() + kinds, 0.0f);
  *w.add_layer() = layer(3 * units, static_cast<int>(head_bias.size()), false, head_bias);
  const int head_inputs = 2 * units + EquivariantGlobalFeatures(peers, evidence, symbol_inputs);
  if (!learned) *w.mutable_stop_head() = layer(head_inputs, 1, false, {stop_bias});
  if (symbols) {
    w.set_message_symbols(s);
    if (kinds > 0) w.set_message_process_kinds(kinds);
    *w.mutable_message_head() = layer(head_inputs, s - kinds * m, false, {});
  }
  *w.mutable_memory_input() = layer(3 * units, 3 * units, false, {});
  *w.mutable_memory_hidden() = layer(units, 3 * units, false, {});
  return w;
}

}  // namespace marla::testing

#endif  // MARLA_TESTS_RANDOM_ACTOR_H_
