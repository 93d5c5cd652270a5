#include "policies/actor.h"

#include <algorithm>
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

ActorNetwork::Layer ActorNetwork::BuildLayer(const DenseLayer& layer, int inputs, const std::string& what) {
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
  return out;
}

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
  if (w.kind() != ACTOR_KIND_UNSPECIFIED && w.kind() != MLP && w.kind() != PERMUTATION_EQUIVARIANT) {
    throw WeightsError("actor weights: unknown kind " + std::to_string(w.kind()));
  }
  net.equivariant_ = w.kind() == PERMUTATION_EQUIVARIANT;
  int inputs = net.observation_size_;
  if (net.equivariant_) {
    const int m = w.num_processes();
    net.peer_counts_ = w.peer_sample_counts();
    net.peer_evidence_ = w.peer_evidence();
    net.peer_width_ = net.peer_counts_ ? 2 * m + 1 : m + 1;
    const int peer_slots = net.observation_size_ - m - (net.peer_evidence_ ? m : 0);
    if (m < 2 || peer_slots < 0 || peer_slots % net.peer_width_ != 0 ||
        ((net.peer_counts_ || net.peer_evidence_) && peer_slots == 0)) {
      throw WeightsError("actor weights: num_processes " + std::to_string(m) + " does not fit observation_size " +
                         std::to_string(net.observation_size_));
    }
    if (net.num_actions_ != m + 1 && net.num_actions_ != 2 * m) {
      throw WeightsError("actor weights: num_actions " + std::to_string(net.num_actions_) + " is neither " +
                         std::to_string(m + 1) + " nor " + std::to_string(2 * m));
    }
    net.num_processes_ = m;
    net.peers_ = peer_slots / net.peer_width_;
    inputs = EquivariantFirstLayerInputs(net.peers_, net.peer_counts_, net.peer_evidence_);
  } else if (w.has_stop_head() || w.has_num_processes() || w.has_peer_sample_counts() || w.has_peer_evidence() ||
             w.has_declaration_log_posterior()) {
    throw WeightsError(
        "actor weights: stop_head, num_processes, peer_sample_counts, peer_evidence and "
        "declaration_log_posterior belong to a PERMUTATION_EQUIVARIANT actor");
  }
  for (int l = 0; l < w.layer_size(); ++l) {
    Layer out = BuildLayer(w.layer(l), inputs, "actor weights: layer " + std::to_string(l));
    inputs = net.equivariant_ ? 3 * static_cast<int>(out.weight.rows()) : static_cast<int>(out.weight.rows());
    net.layers_.push_back(std::move(out));
  }
  if (net.layers_.back().tanh) throw WeightsError("actor weights: the output layer must be LINEAR (logits)");
  if (!net.equivariant_) {
    if (inputs != net.num_actions_) {
      throw WeightsError("actor weights: last layer has " + std::to_string(inputs) + " outputs, expected num_actions " +
                         std::to_string(net.num_actions_));
    }
    return net;
  }
  const bool learned = net.num_actions_ == 2 * net.num_processes_;
  const int head_outputs = static_cast<int>(net.layers_.back().weight.rows());
  if (head_outputs != (learned ? 2 : 1)) {
    throw WeightsError("actor weights: the per-process head has " + std::to_string(head_outputs) +
                       " outputs, expected " + (learned ? "2" : "1"));
  }
  if (net.layers_.size() < 2) throw WeightsError("actor weights: an equivariant actor needs a hidden layer");
  for (size_t l = 0; l + 1 < net.layers_.size(); ++l) {
    // EquivariantLogits applies tanh to every hidden layer: a message saying otherwise is wrong.
    if (!net.layers_[l].tanh) throw WeightsError("actor weights: hidden layer " + std::to_string(l) + " must be TANH");
  }
  if (w.declaration_log_posterior() && !learned) {
    throw WeightsError("actor weights: declaration_log_posterior needs LEARNED declarations (2M actions), got " +
                       std::to_string(net.num_actions_) + " actions");
  }
  net.declaration_log_posterior_ = w.declaration_log_posterior();
  if (learned != !w.has_stop_head()) {
    throw WeightsError(std::string("actor weights: stop_head ") + (learned ? "given" : "missing") + " for " +
                       std::to_string(net.num_actions_) + " actions");
  }
  if (!learned) {
    const int hidden = static_cast<int>(net.layers_[net.layers_.size() - 2].weight.rows());
    net.stop_head_ = BuildLayer(w.stop_head(), 2 * hidden + EquivariantGlobalFeatures(net.peers_, net.peer_evidence_),
                                "actor weights: stop_head");
    if (net.stop_head_.tanh || net.stop_head_.weight.rows() != 1) {
      throw WeightsError("actor weights: stop_head must be LINEAR with 1 output");
    }
  }
  return net;
}

void ActorNetwork::Logits(const float* obs, int batch, RowMatrix& logits) const {
  if (equivariant_) {
    EquivariantLogits(obs, batch, logits);
  } else {
    MlpLogits(obs, batch, logits);
  }
}

void ActorNetwork::MlpLogits(const float* obs, int batch, RowMatrix& logits) const {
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

void ActorNetwork::Pool(const RowMatrix& h, int batch, RowMatrix& out) const {
  const int m = num_processes_, width = static_cast<int>(h.cols());
  out.resize(batch, 2 * width);
  for (int b = 0; b < batch; ++b) {
    const auto group = h.middleRows(static_cast<Eigen::Index>(b) * m, m);
    out.row(b).head(width) = group.colwise().sum() / static_cast<float>(m);
    out.row(b).tail(width) = group.colwise().maxCoeff();
  }
}

void ActorNetwork::EquivariantLogits(const float* obs, int batch, RowMatrix& logits) const {
  const int m = num_processes_, f = EquivariantProcessFeatures(peers_, peer_counts_, peer_evidence_),
            g = EquivariantGlobalFeatures(peers_, peer_evidence_), pw = peer_width_, per_peer = peer_counts_ ? 3 : 2;
  const int evidence_feature = 2 + per_peer * peers_, evidence_global = 2 + peers_;
  // A layer's input row for process i is [own_i, context], the context being the same for all
  // processes of a sample: so W [own_i, context] + b = W_own own_i + (W_context context + b),
  // and the second term is computed once per sample, not once per process.
  RowMatrix& own = scratch_a_;
  RowMatrix& context = pooled_;
  own.resize(static_cast<Eigen::Index>(batch) * m, f);
  context.resize(batch, f + g);
  global_.resize(batch, g);
  for (int b = 0; b < batch; ++b) {
    const float* o = obs + static_cast<size_t>(b) * observation_size_;
    float top = o[0];
    for (int i = 1; i < m; ++i) top = std::max(top, o[i]);
    global_(b, 0) = top;
    global_(b, 1) = std::log(std::max(1.0f - top, 1e-7f)) / 10.0f;
    const float log_top = std::log(std::max(top, 1e-12f));
    for (int j = 0; j < peers_; ++j) global_(b, 2 + j) = o[m + j * pw + m];
    auto rows = own.middleRows(static_cast<Eigen::Index>(b) * m, m);
    for (int i = 0; i < m; ++i) {
      rows(i, 0) = o[i];
      rows(i, 1) = (std::log(std::max(o[i], 1e-12f)) - log_top) / 10.0f;
      for (int j = 0; j < peers_; ++j) {
        const float msg = o[m + j * pw + i], stopped = o[m + j * pw + m];
        rows(i, 2 + per_peer * j) = msg * (1.0f - stopped);
        rows(i, 3 + per_peer * j) = msg * stopped;
        if (peer_counts_) rows(i, 4 + per_peer * j) = o[m + j * pw + m + 1 + i];
      }
    }
    if (peer_evidence_) {
      const float* ev = o + m + peers_ * pw;
      // 1 - q* as rest / (1 + rest), rest the mass of all but the (first) top entry: no
      // cancellation when q* is near 1.
      float z_top = -INFINITY;
      int arg_top = 0;
      for (int i = 0; i < m; ++i) {
        const float z = std::log(std::max(o[i], 1e-12f)) + 10.0f * ev[i];
        if (z > z_top) z_top = z, arg_top = i;
      }
      float rest = 0.0f;
      for (int i = 0; i < m; ++i) {
        const float z = std::log(std::max(o[i], 1e-12f)) + 10.0f * ev[i] - z_top;
        rows(i, evidence_feature) = ev[i];
        rows(i, evidence_feature + 1) = z / 10.0f;
        if (i != arg_top) rest += std::exp(z);
      }
      global_(b, evidence_global) = 1.0f / (1.0f + rest);
      global_(b, evidence_global + 1) = std::log(std::max(rest / (1.0f + rest), 1e-7f)) / 10.0f;
    }
    context.row(b).head(f) = rows.colwise().sum() / static_cast<float>(m);
    context.row(b).tail(g) = global_.row(b);
  }
  RowMatrix& out = scratch_b_;
  for (size_t l = 0; l < layers_.size(); ++l) {
    const Layer& layer = layers_[l];
    const Eigen::Index own_width = own.cols(), context_width = context.cols();
    out.noalias() = own * layer.weight.leftCols(own_width).transpose();
    context_out_.noalias() = context * layer.weight.rightCols(context_width).transpose();
    context_out_.rowwise() += layer.bias;
    for (int b = 0; b < batch; ++b) {
      out.middleRows(static_cast<Eigen::Index>(b) * m, m).rowwise() += context_out_.row(b);
    }
    if (l + 1 == layers_.size()) break;
    out = out.array().tanh();
    Pool(out, batch, context);
    own.swap(out);
  }
  const RowMatrix& head = out;
  logits.resize(batch, num_actions_);
  for (int b = 0; b < batch; ++b) {
    for (int i = 0; i < m; ++i) logits(b, i) = head(static_cast<Eigen::Index>(b) * m + i, 0);
  }
  if (num_actions_ == 2 * m) {
    for (int b = 0; b < batch; ++b) {
      const float* o = obs + static_cast<size_t>(b) * observation_size_;
      for (int i = 0; i < m; ++i) {
        const float prior = declaration_log_posterior_ ? std::log(std::max(o[i], 1e-12f)) : 0.0f;
        logits(b, m + i) = head(static_cast<Eigen::Index>(b) * m + i, 1) + prior;
      }
    }
    return;
  }
  // The stop head reads [mean_k h_k, max_k h_k, g] of the last hidden layer: `context` then.
  const Eigen::Index pooled_width = context.cols();
  context_out_.noalias() = context * stop_head_.weight.leftCols(pooled_width).transpose();
  context_out_.noalias() += global_ * stop_head_.weight.rightCols(g).transpose();
  logits.col(m) = context_out_.col(0).array() + stop_head_.bias(0);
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
