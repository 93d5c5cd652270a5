#include "common/actor.h"

#include <cmath>
#include <cstring>
#include <string>

namespace marla {
namespace {

std::vector<float> FloatsFromBytes(const std::string& bytes, size_t expected, const std::string& what) {
  if (bytes.size() != expected * sizeof(float)) {
    throw WeightsError(what + ": " + std::to_string(bytes.size()) + " bytes, expected " +
                       std::to_string(expected * sizeof(float)));
  }
  std::vector<float> out(expected);
  std::memcpy(out.data(), bytes.data(), bytes.size());
  for (size_t i = 0; i < expected; ++i) {
    if (!std::isfinite(out[i])) throw WeightsError(what + ": value " + std::to_string(i) + " is not finite");
  }
  return out;
}

}  // namespace

ActorNetwork ActorNetwork::FromProto(const ActorWeights& w) {
  ActorNetwork net;
  net.policy_version_ = w.policy_version();
  net.observation_size_ = w.observation_size();
  net.num_actions_ = w.num_actions();
  if (net.observation_size_ < 1 || net.observation_size_ > kMaxLayerWidth) {
    throw WeightsError("actor weights: observation_size " + std::to_string(net.observation_size_) + " out of range");
  }
  if (net.num_actions_ < 2 || net.num_actions_ > kMaxLayerWidth) {
    throw WeightsError("actor weights: num_actions " + std::to_string(net.num_actions_) + " out of range");
  }
  if (w.layer_size() < 1 || w.layer_size() > kMaxLayers) {
    throw WeightsError("actor weights: " + std::to_string(w.layer_size()) + " layers, need 1 to " +
                       std::to_string(kMaxLayers));
  }
  int inputs = net.observation_size_;
  for (int l = 0; l < w.layer_size(); ++l) {
    const DenseLayer& layer = w.layer(l);
    const std::string what = "actor weights: layer " + std::to_string(l);
    if (layer.inputs() != inputs) {
      throw WeightsError(what + " has " + std::to_string(layer.inputs()) + " inputs, expected " + std::to_string(inputs));
    }
    if (layer.outputs() < 1 || layer.outputs() > kMaxLayerWidth) {
      throw WeightsError(what + " has " + std::to_string(layer.outputs()) + " outputs");
    }
    if (layer.activation() != DenseLayer::TANH && layer.activation() != DenseLayer::LINEAR) {
      throw WeightsError(what + " has no activation");
    }
    const auto weight = FloatsFromBytes(layer.weight(), static_cast<size_t>(layer.outputs()) * inputs, what + " weight");
    const auto bias = FloatsFromBytes(layer.bias(), layer.outputs(), what + " bias");
    Layer out;
    out.weight = Eigen::Map<const RowMatrix>(weight.data(), layer.outputs(), inputs);
    out.bias = Eigen::Map<const Eigen::RowVectorXf>(bias.data(), layer.outputs());
    out.tanh = layer.activation() == DenseLayer::TANH;
    net.layers_.push_back(std::move(out));
    inputs = layer.outputs();
  }
  if (inputs != net.num_actions_) {
    throw WeightsError("actor weights: last layer has " + std::to_string(inputs) + " outputs, expected num_actions " +
                       std::to_string(net.num_actions_));
  }
  if (!net.layers_.empty() && net.layers_.back().tanh) {
    throw WeightsError("actor weights: the output layer must be LINEAR (logits)");
  }
  return net;
}

void ActorNetwork::Logits(const float* obs, int batch, RowMatrix& logits) const {
  Eigen::Map<const RowMatrix> x(obs, batch, observation_size_);
  const RowMatrix* in = nullptr;
  for (size_t l = 0; l < layers_.size(); ++l) {
    const Layer& layer = layers_[l];
    RowMatrix& out = l + 1 == layers_.size() ? logits : (l % 2 == 0 ? scratch_a_ : scratch_b_);
    out.resize(batch, layer.weight.rows());
    if (in == nullptr) {
      out.noalias() = x * layer.weight.transpose();
    } else {
      out.noalias() = *in * layer.weight.transpose();
    }
    out.rowwise() += layer.bias;
    if (layer.tanh) out = out.array().tanh();
    in = &out;
  }
}

DenseLayer MakeDenseLayer(int inputs, int outputs, const float* weight, const float* bias,
                          DenseLayer::Activation activation) {
  DenseLayer layer;
  layer.set_inputs(inputs);
  layer.set_outputs(outputs);
  layer.set_weight(std::string(reinterpret_cast<const char*>(weight), sizeof(float) * inputs * outputs));
  layer.set_bias(std::string(reinterpret_cast<const char*>(bias), sizeof(float) * outputs));
  layer.set_activation(activation);
  return layer;
}

}  // namespace marla
