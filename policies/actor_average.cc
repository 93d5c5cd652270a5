#include "policies/actor_average.h"

#include <algorithm>
#include <cstring>
#include <stdexcept>
#include <string>

#include "policies/actor.h"

namespace marla {
namespace {

// Each actor's name in messages ("actor I", or its checkpoint's path).
using Names = std::vector<std::string>;

void CheckSameShape(const DenseLayer& first, const DenseLayer& other, const std::string& name,
                    const std::string& first_name, const std::string& what) {
  if (first.inputs() != other.inputs() || first.outputs() != other.outputs())
    throw WeightsError(name + ": " + what + " is " + std::to_string(other.outputs()) + "x" +
                       std::to_string(other.inputs()) + ", " + first_name + "'s is " + std::to_string(first.outputs()) +
                       "x" + std::to_string(first.inputs()));
  if (first.activation() != other.activation())
    throw WeightsError(name + ": " + what + " has another activation than " + first_name + "'s");
  if (first.weight().size() != other.weight().size() || first.bias().size() != other.bias().size())
    throw WeightsError(name + ": " + what + " holds another number of bytes than " + first_name + "'s");
}

// Adds `bytes` (little-endian float32, as DenseLayer holds them) into `sum`.
void Accumulate(const std::string& bytes, std::vector<double>& sum) {
  sum.resize(bytes.size() / sizeof(float), 0.0);
  for (size_t i = 0; i < sum.size(); ++i) {
    float value;
    std::memcpy(&value, bytes.data() + i * sizeof(float), sizeof(float));
    sum[i] += value;
  }
}

std::string MeanBytes(const std::vector<double>& sum, size_t count) {
  std::string bytes(sum.size() * sizeof(float), '\0');
  for (size_t i = 0; i < sum.size(); ++i) {
    const float value = static_cast<float>(sum[i] / static_cast<double>(count));
    std::memcpy(bytes.data() + i * sizeof(float), &value, sizeof(float));
  }
  return bytes;
}

// The layers of an actor in a fixed order, with their names for messages; absent optional
// layers are left out, so two actors match only if they hold the same ones.
std::vector<std::pair<std::string, const DenseLayer*>> LayersOf(const ActorWeights& actor) {
  std::vector<std::pair<std::string, const DenseLayer*>> layers;
  layers.reserve(static_cast<size_t>(actor.layer_size()) + 4);
  for (int i = 0; i < actor.layer_size(); ++i) layers.emplace_back("layer " + std::to_string(i), &actor.layer(i));
  if (actor.has_stop_head()) layers.emplace_back("stop_head", &actor.stop_head());
  if (actor.has_message_head()) layers.emplace_back("message_head", &actor.message_head());
  if (actor.has_memory_input()) layers.emplace_back("memory_input", &actor.memory_input());
  if (actor.has_memory_hidden()) layers.emplace_back("memory_hidden", &actor.memory_hidden());
  return layers;
}

std::vector<DenseLayer*> MutableLayersOf(ActorWeights& actor) {
  std::vector<DenseLayer*> layers;
  layers.reserve(static_cast<size_t>(actor.layer_size()) + 4);
  for (int i = 0; i < actor.layer_size(); ++i) layers.push_back(actor.mutable_layer(i));
  if (actor.has_stop_head()) layers.push_back(actor.mutable_stop_head());
  if (actor.has_message_head()) layers.push_back(actor.mutable_message_head());
  if (actor.has_memory_input()) layers.push_back(actor.mutable_memory_input());
  if (actor.has_memory_hidden()) layers.push_back(actor.mutable_memory_hidden());
  return layers;
}

// Everything but the weights' values and the version must be the first actor's.
void CheckSameOptions(const ActorWeights& first, const ActorWeights& other, const std::string& name,
                      const std::string& first_name) {
  ActorWeights a = first, b = other;
  for (ActorWeights* actor : {&a, &b}) {
    actor->clear_policy_version();
    for (DenseLayer* layer : MutableLayersOf(*actor)) {
      layer->clear_weight();
      layer->clear_bias();
    }
  }
  if (a.SerializeAsString() != b.SerializeAsString())
    throw WeightsError(name + ": another kind, size or option than " + first_name + " (" + b.ShortDebugString() +
                       " against " + a.ShortDebugString() + ")");
}

ActorWeights AverageNamed(const std::vector<ActorWeights>& actors, const Names& names) {
  if (actors.empty()) throw std::invalid_argument("AverageActorWeights: no actors to average");
  const auto first_layers = LayersOf(actors[0]);
  std::vector<std::vector<double>> weight_sums(first_layers.size()), bias_sums(first_layers.size());
  uint64_t version = 0;
  for (size_t index = 0; index < actors.size(); ++index) {
    const ActorWeights& actor = actors[index];
    try {
      ActorNetwork::FromProto(actor);
    } catch (const WeightsError& e) {
      throw WeightsError(names[index] + ": " + e.what());
    }
    const auto layers = LayersOf(actor);
    if (layers.size() != first_layers.size())
      throw WeightsError(names[index] + ": " + std::to_string(layers.size()) + " layers, " + names[0] + " has " +
                         std::to_string(first_layers.size()));
    for (size_t l = 0; l < layers.size(); ++l) {
      if (layers[l].first != first_layers[l].first)
        throw WeightsError(names[index] + ": " + layers[l].first + " where " + names[0] + " has " +
                           first_layers[l].first);
      CheckSameShape(*first_layers[l].second, *layers[l].second, names[index], names[0], layers[l].first);
      Accumulate(layers[l].second->weight(), weight_sums[l]);
      Accumulate(layers[l].second->bias(), bias_sums[l]);
    }
    CheckSameOptions(actors[0], actor, names[index], names[0]);
    version = std::max(version, actor.policy_version());
  }
  ActorWeights average = actors[0];
  average.set_policy_version(version);
  const std::vector<DenseLayer*> layers = MutableLayersOf(average);
  for (size_t l = 0; l < layers.size(); ++l) {
    layers[l]->set_weight(MeanBytes(weight_sums[l], actors.size()));
    layers[l]->set_bias(MeanBytes(bias_sums[l], actors.size()));
  }
  return average;
}

}  // namespace

ActorWeights AverageActorWeights(const std::vector<ActorWeights>& actors) {
  Names names;
  for (size_t i = 0; i < actors.size(); ++i) names.push_back("actor " + std::to_string(i));
  return AverageNamed(actors, names);
}

Checkpoint AverageCheckpoints(const std::vector<NamedCheckpoint>& checkpoints) {
  if (checkpoints.empty()) throw std::invalid_argument("AverageCheckpoints: no checkpoints to average");
  size_t newest = 0;
  for (size_t i = 1; i < checkpoints.size(); ++i)
    if (checkpoints[i].checkpoint.updates() > checkpoints[newest].checkpoint.updates()) newest = i;
  const Checkpoint& reference = checkpoints[newest].checkpoint;
  const std::string env = reference.config().env().SerializeAsString();
  const std::string model = reference.observation_model().SerializeAsString();
  std::vector<ActorWeights> actors;
  Names names;
  for (const NamedCheckpoint& named : checkpoints) {
    const auto differs = [&](const std::string& what) {
      return WeightsError(named.name + " was trained on another " + what + " than " + checkpoints[newest].name +
                          ": the average is of one run's checkpoints");
    };
    if (named.checkpoint.config().env().SerializeAsString() != env) throw differs("scenario (config.env)");
    if (named.checkpoint.observation_model().SerializeAsString() != model) throw differs("observation model");
    actors.push_back(named.checkpoint.actor());
    names.push_back(named.name);
  }
  Checkpoint average;
  *average.mutable_config() = reference.config();
  *average.mutable_observation_model() = reference.observation_model();
  *average.mutable_actor() = AverageNamed(actors, names);
  average.set_agent_steps(reference.agent_steps());
  average.set_episodes(reference.episodes());
  average.set_updates(reference.updates());
  average.set_policy_version(reference.policy_version());
  return average;
}

}  // namespace marla
