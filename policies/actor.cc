#include "policies/actor.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>

#include "policies/dense_kernels.h"
#include "process/heap.h"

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
  out.weight_t = out.weight.transpose();
  out.tanh = layer.activation() == DenseLayer::TANH;
  return out;
}

ActorNetwork ActorNetwork::FromProto(const ActorWeights& w) {
  KeepLargeBuffersOnTheHeap();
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
  if (w.kind() != ACTOR_KIND_UNSPECIFIED && w.kind() != MLP && w.kind() != PERMUTATION_EQUIVARIANT &&
      w.kind() != RECURRENT_EQUIVARIANT) {
    throw WeightsError("actor weights: unknown kind " + std::to_string(w.kind()));
  }
  net.equivariant_ = w.kind() == PERMUTATION_EQUIVARIANT || w.kind() == RECURRENT_EQUIVARIANT;
  if ((w.kind() == RECURRENT_EQUIVARIANT) != (w.has_memory_input() || w.has_memory_hidden())) {
    throw WeightsError(
        "actor weights: memory_input and memory_hidden belong to a RECURRENT_EQUIVARIANT actor, "
        "and it needs both");
  }
  net.base_actions_ = net.num_actions_;
  int inputs = net.observation_size_;
  if (net.equivariant_) {
    const int m = w.num_processes();
    if (w.has_message_symbols() != w.has_message_head() ||
        (w.has_message_symbols() && (w.message_symbols() < 2 || w.message_symbols() > kMaxLayerWidth ||
                                     net.num_actions_ % w.message_symbols() != 0))) {
      throw WeightsError("actor weights: message_symbols " + std::to_string(w.message_symbols()) +
                         " and message_head must come together, the symbols dividing num_actions " +
                         std::to_string(net.num_actions_));
    }
    net.symbols_ = w.has_message_symbols() ? w.message_symbols() : 1;
    net.base_actions_ = net.num_actions_ / net.symbols_;
    net.process_kinds_ = w.message_process_kinds();
    if (w.has_message_process_kinds() && net.process_kinds_ != 0 &&
        (!w.has_message_symbols() || m < 2 || net.process_kinds_ != MessageProcessKinds(net.symbols_, m))) {
      throw WeightsError("actor weights: message_process_kinds " + std::to_string(net.process_kinds_) +
                         ", expected 0 or " + std::to_string(m < 2 ? 0 : MessageProcessKinds(net.symbols_, m)) +
                         " for message_symbols " + std::to_string(w.message_symbols()) + " over num_processes " +
                         std::to_string(m));
    }
    net.peer_counts_ = w.peer_sample_counts();
    net.peer_evidence_ = w.peer_evidence();
    net.own_sample_ = w.own_last_sample();
    // Under LEARNED_SYMBOLS a peer's slots are the one-hot of its symbol, then (peer_sample_counts)
    // a count per symbol: two sets of S read alike.
    net.symbol_sets_ = net.symbols_ > 1 && net.peer_counts_ ? 2 : 1;
    net.peer_width_ = net.symbols_ > 1 ? net.symbol_sets_ * net.symbols_ : net.peer_counts_ ? 2 * m + 1 : m + 1;
    const int peer_slots = net.observation_size_ - m - (net.peer_evidence_ ? m : 0) - (net.own_sample_ ? 2 * m : 0);
    if (m < 2 || peer_slots < 0 || peer_slots % net.peer_width_ != 0 ||
        ((net.peer_counts_ || net.peer_evidence_) && peer_slots == 0)) {
      throw WeightsError("actor weights: num_processes " + std::to_string(m) + " does not fit observation_size " +
                         std::to_string(net.observation_size_));
    }
    if (net.base_actions_ != m + 1 && net.base_actions_ != 2 * m) {
      throw WeightsError("actor weights: num_actions " + std::to_string(net.num_actions_) + " is neither " +
                         std::to_string(m + 1) + " nor " + std::to_string(2 * m) + " per symbol");
    }
    net.num_processes_ = m;
    if (net.symbols_ > 1) {
      net.symbol_peers_ = peer_slots / net.peer_width_;
      net.symbol_inputs_ = net.symbol_peers_ * net.symbol_sets_ * (net.symbols_ - net.process_kinds_ * m);
      net.symbol_features_ = net.symbol_peers_ * net.symbol_sets_ * net.process_kinds_;
    } else {
      net.peers_ = peer_slots / net.peer_width_;
    }
    inputs = EquivariantFirstLayerInputs(net.peers_, net.peer_counts_, net.peer_evidence_, net.symbol_inputs_,
                                         net.symbol_features_, net.own_sample_);
  } else if (w.has_stop_head() || w.has_num_processes() || w.has_peer_sample_counts() || w.has_peer_evidence() ||
             w.has_declaration_log_posterior() || w.has_message_symbols() || w.has_message_head() ||
             w.has_message_process_kinds() || w.has_own_last_sample()) {
    throw WeightsError(
        "actor weights: stop_head, num_processes, peer_sample_counts, peer_evidence, "
        "declaration_log_posterior, message_symbols, message_head, message_process_kinds and own_last_sample "
        "belong to a PERMUTATION_EQUIVARIANT actor");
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
  const bool learned = net.base_actions_ == 2 * net.num_processes_;
  const int head_outputs = static_cast<int>(net.layers_.back().weight.rows());
  if (head_outputs != (learned ? 2 : 1) + net.process_kinds_) {
    throw WeightsError("actor weights: the per-process head has " + std::to_string(head_outputs) +
                       " outputs, expected " + std::to_string((learned ? 2 : 1) + net.process_kinds_));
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
  const int hidden = static_cast<int>(net.layers_[net.layers_.size() - 2].weight.rows());
  const int head_inputs = 2 * hidden + EquivariantGlobalFeatures(net.peers_, net.peer_evidence_, net.symbol_inputs_);
  if (!learned) {
    net.stop_head_ = BuildLayer(w.stop_head(), head_inputs, "actor weights: stop_head");
    if (net.stop_head_.tanh || net.stop_head_.weight.rows() != 1) {
      throw WeightsError("actor weights: stop_head must be LINEAR with 1 output");
    }
  }
  if (net.symbols_ > 1) {
    net.message_head_ = BuildLayer(w.message_head(), head_inputs, "actor weights: message_head");
    if (net.message_head_.tanh ||
        net.message_head_.weight.rows() != net.symbols_ - net.process_kinds_ * net.num_processes_) {
      throw WeightsError("actor weights: message_head has " + std::to_string(net.message_head_.weight.rows()) +
                         " outputs" + (net.message_head_.tanh ? " and TANH" : "") + ", must be LINEAR with " +
                         std::to_string(net.symbols_ - net.process_kinds_ * net.num_processes_) +
                         " (message_symbols - message_process_kinds x num_processes)");
    }
  }
  if (w.kind() == RECURRENT_EQUIVARIANT) {
    const int units = static_cast<int>(net.layers_[0].weight.rows());
    net.memory_input_ = BuildLayer(w.memory_input(), 3 * units, "actor weights: memory_input");
    net.memory_hidden_ = BuildLayer(w.memory_hidden(), units, "actor weights: memory_hidden");
    for (const Layer* layer : {&net.memory_input_, &net.memory_hidden_}) {
      if (layer->tanh || layer->weight.rows() != 3 * units) {
        throw WeightsError("actor weights: memory_input and memory_hidden must be LINEAR with 3 x " +
                           std::to_string(units) + " outputs (layer 0's units)");
      }
    }
    net.memory_width_ = units;
  }
  return net;
}

void ActorNetwork::Logits(const float* obs, int batch, RowMatrix& logits, float* memory) const {
  if (recurrent() && memory == nullptr) {
    throw std::invalid_argument("ActorNetwork::Logits: a recurrent actor needs each row's memory");
  }
  logits.resize(batch, num_actions_);
  // A pass over at most kRowsPerPass rows keeps its scratch in the core's cache.
  constexpr int kRowsPerPass = 256;
  for (int start = 0; start < batch; start += kRowsPerPass) {
    const int rows = std::min(kRowsPerPass, batch - start);
    const float* in = obs + static_cast<size_t>(start) * observation_size_;
    float* out = logits.data() + static_cast<size_t>(start) * num_actions_;
    if (equivariant_) {
      EquivariantLogits(in, rows, out, recurrent() ? memory + static_cast<size_t>(start) * memory_size() : nullptr);
    } else {
      MlpLogits(in, rows, out);
    }
  }
}

void ActorNetwork::MlpLogits(const float* obs, int batch, float* logits) const {
  const float* in = obs;
  int inputs = observation_size_;
  for (size_t l = 0; l < layers_.size(); ++l) {
    const Layer& layer = layers_[l];
    const int outputs = static_cast<int>(layer.weight.rows());
    float* out = logits;
    if (l + 1 < layers_.size()) {
      RowMatrix& scratch = l % 2 == 0 ? scratch_a_ : scratch_b_;
      scratch.resize(batch, outputs);
      out = scratch.data();
    }
    AffineRows(in, batch, inputs, layer.weight_t.data(), outputs, layer.bias.data(), batch, layer.tanh, out);
    in = out;
    inputs = outputs;
  }
}

void ActorNetwork::EquivariantFeatures(const float* obs, int batch) const {
  const int m = num_processes_,
            f = EquivariantProcessFeatures(peers_, peer_counts_, peer_evidence_, symbol_features_, own_sample_),
            g = EquivariantGlobalFeatures(peers_, peer_evidence_, symbol_inputs_), pw = peer_width_,
            per_peer = peer_counts_ ? 3 : 2;
  const int evidence_feature = 2 + per_peer * peers_, evidence_global = 2 + peers_;
  RowMatrix& own = scratch_a_;
  RowMatrix& context = pooled_;
  own.resize(static_cast<Eigen::Index>(batch) * m, f);
  context.resize(batch, f + g);
  global_.resize(batch, g);
  log_posterior_.resize(m);
  for (int b = 0; b < batch; ++b) {
    const float* o = obs + static_cast<size_t>(b) * observation_size_;
    float top = o[0];
    for (int i = 1; i < m; ++i) top = std::max(top, o[i]);
    global_(b, 0) = top;
    global_(b, 1) = std::log(std::max(1.0f - top, 1e-7f)) / 10.0f;
    const float log_top = std::log(std::max(top, 1e-12f));
    for (int j = 0; j < peers_; ++j) global_(b, 2 + j) = o[m + j * pw + m];
    auto rows = own.middleRows(static_cast<Eigen::Index>(b) * m, m);
    for (int i = 0; i < m; ++i) log_posterior_[i] = std::log(std::max(o[i], 1e-12f));
    for (int i = 0; i < m; ++i) {
      rows(i, 0) = o[i];
      rows(i, 1) = (log_posterior_[i] - log_top) / 10.0f;
      for (int j = 0; j < peers_; ++j) {
        const float msg = o[m + j * pw + i], stopped = o[m + j * pw + m];
        rows(i, 2 + per_peer * j) = msg * (1.0f - stopped);
        rows(i, 3 + per_peer * j) = msg * stopped;
        if (peer_counts_) rows(i, 4 + per_peer * j) = o[m + j * pw + m + 1 + i];
      }
    }
    if (peer_evidence_) {
      // Just before the own-sample pair (under LEARNED_SYMBOLS: env.pooled_code_view's view).
      const float* ev = o + observation_size_ - (own_sample_ ? 3 : 1) * m;
      // 1 - q* as rest / (1 + rest), rest the mass of all but the (first) top entry: no
      // cancellation when q* is near 1.
      float z_top = -INFINITY;
      int arg_top = 0;
      for (int i = 0; i < m; ++i) {
        const float z = log_posterior_[i] + 10.0f * ev[i];
        if (z > z_top) z_top = z, arg_top = i;
      }
      float rest = 0.0f;
      for (int i = 0; i < m; ++i) {
        const float z = log_posterior_[i] + 10.0f * ev[i] - z_top;
        rows(i, evidence_feature) = ev[i];
        rows(i, evidence_feature + 1) = z / 10.0f;
        if (i != arg_top) rest += std::exp(z);
      }
      global_(b, evidence_global) = 1.0f / (1.0f + rest);
      global_(b, evidence_global + 1) = std::log(std::max(rest / (1.0f + rest), 1e-7f)) / 10.0f;
    }
    // Received symbols (each set: this round's one-hot, then the counts): r M + i (r < R) a
    // feature of process i, the others global.
    const int kinds = process_kinds_, addressed = kinds * m, free = symbols_ - addressed;
    const int symbol_base = f - symbol_features_ - (own_sample_ ? 2 : 0);
    for (int set = 0; set < symbol_peers_ * symbol_sets_; ++set) {
      const int j = set / symbol_sets_;
      const float* slots = o + m + static_cast<size_t>(j) * pw + static_cast<size_t>(set % symbol_sets_) * symbols_;
      for (int r = 0; r < kinds; ++r)
        for (int i = 0; i < m; ++i) rows(i, symbol_base + set * kinds + r) = slots[r * m + i];
      for (int t = 0; t < free; ++t) global_(b, g - symbol_inputs_ + set * free + t) = slots[addressed + t];
    }
    if (own_sample_) {
      const float* last = o + observation_size_ - 2 * m;
      for (int i = 0; i < m; ++i) rows(i, f - 2) = last[i], rows(i, f - 1) = last[m + i];
    }
    // The mean over the processes, summed in one order: Eigen's colwise().sum() sums a block in
    // an order that depends on its alignment, i.e. on the row's place in the batch.
    for (int c = 0; c < f; ++c) {
      float sum = 0.0f;
      for (int i = 0; i < m; ++i) sum += rows(i, c);
      context(b, c) = sum / static_cast<float>(m);
    }
    context.row(b).tail(g) = global_.row(b);
  }
}

void ActorNetwork::MemoryStep(int batch, const RowMatrix& context, float* memory) const {
  const int m = num_processes_, h = memory_width_, gates = 3 * h;
  const int64_t rows = static_cast<int64_t>(batch) * m;
  RowMatrix& x = scratch_b_;
  // The input gates as a layer's: the context term once per sample (context_out_), then the rows.
  context_out_.resize(batch, gates);
  AffineRows(context.data(), batch, 2 * h, memory_input_.weight_t.data() + static_cast<size_t>(h) * gates, gates,
             memory_input_.bias.data(), batch, false, context_out_.data());
  gates_input_.resize(rows, gates);
  AffineRows(x.data(), rows, h, memory_input_.weight_t.data(), gates, context_out_.data(), m, false,
             gates_input_.data());
  gates_hidden_.resize(rows, gates);
  AffineRows(memory, rows, h, memory_hidden_.weight_t.data(), gates, memory_hidden_.bias.data(), rows, false,
             gates_hidden_.data());
  memory_out_.resize(rows, h);
  GruStep(gates_input_.data(), gates_hidden_.data(), rows, h, memory, memory_out_.data());
  x += memory_out_;  // the later layers read x + h'
}

void ActorNetwork::HeadRows(const Layer& head, const RowMatrix& context, int batch) const {
  const int outputs = static_cast<int>(head.weight.rows()), pooled_width = static_cast<int>(context.cols()),
            g = static_cast<int>(global_.cols());
  head_partial_.resize(batch, outputs);
  AffineRows(context.data(), batch, pooled_width, head.weight_t.data(), outputs, head.bias.data(), batch, false,
             head_partial_.data());
  context_out_.resize(batch, outputs);
  AffineRows(global_.data(), batch, g, head.weight_t.data() + static_cast<size_t>(pooled_width) * outputs, outputs,
             head_partial_.data(), 1, false, context_out_.data());
}

void ActorNetwork::EquivariantLogits(const float* obs, int batch, float* logits, float* memory) const {
  const int m = num_processes_;
  EquivariantFeatures(obs, batch);
  // A layer's input row for process i is [own_i, context], the context being the same for all
  // processes of a sample: so W [own_i, context] + b = W_own own_i + (W_context context + b),
  // and the second term is computed once per sample, not once per process.
  RowMatrix& own = scratch_a_;
  RowMatrix& context = pooled_;
  RowMatrix& out = scratch_b_;
  const int64_t process_rows = static_cast<int64_t>(batch) * m;
  for (size_t l = 0; l < layers_.size(); ++l) {
    const Layer& layer = layers_[l];
    const int outputs = static_cast<int>(layer.weight.rows()), own_width = static_cast<int>(own.cols()),
              context_width = static_cast<int>(context.cols());
    const bool hidden = l + 1 < layers_.size();
    context_out_.resize(batch, outputs);
    AffineRows(context.data(), batch, context_width, layer.weight_t.data() + static_cast<size_t>(own_width) * outputs,
               outputs, layer.bias.data(), batch, false, context_out_.data());
    out.resize(process_rows, outputs);
    AffineRows(own.data(), process_rows, own_width, layer.weight_t.data(), outputs, context_out_.data(), m, hidden,
               out.data());
    if (!hidden) break;
    context.resize(batch, 2 * outputs);
    MeanMaxPool(out.data(), batch, m, outputs, context.data());
    if (l == 0 && memory != nullptr) {
      MemoryStep(batch, context, memory);
      MeanMaxPool(out.data(), batch, m, outputs, context.data());
    }
    own.swap(out);
  }
  const RowMatrix& head = out;
  const bool learned = base_actions_ == 2 * m;
  for (int b = 0; b < batch; ++b) {
    float* row = logits + static_cast<size_t>(b) * num_actions_;
    for (int i = 0; i < m; ++i) row[i] = head(static_cast<Eigen::Index>(b) * m + i, 0);
    if (!learned) continue;
    const float* o = obs + static_cast<size_t>(b) * observation_size_;
    for (int i = 0; i < m; ++i) {
      const float prior = declaration_log_posterior_ ? std::log(std::max(o[i], 1e-12f)) : 0.0f;
      row[m + i] = head(static_cast<Eigen::Index>(b) * m + i, 1) + prior;
    }
  }
  // The stop and message heads read [mean_k h_k, max_k h_k, g] of the last hidden layer: `context` then.
  if (!learned) {
    HeadRows(stop_head_, context, batch);
    for (int b = 0; b < batch; ++b) logits[static_cast<size_t>(b) * num_actions_ + m] = context_out_(b, 0);
  }
  if (symbols_ == 1) return;
  HeadRows(message_head_, context, batch);
  // Action symbol * A + a: logit(a) + logit(symbol), filled from the last symbol down so the
  // base logits in the first A entries are read before symbol 0 overwrites them. Symbol r M + i
  // (r < R) has the per-process head's output after the base ones at process i.
  const int addressed = process_kinds_ * m, head_base = learned ? 2 : 1;
  for (int b = 0; b < batch; ++b) {
    float* row = logits + static_cast<size_t>(b) * num_actions_;
    for (int symbol = symbols_ - 1; symbol >= 0; --symbol) {
      const float z = symbol < addressed ? head(static_cast<Eigen::Index>(b) * m + symbol % m, head_base + symbol / m)
                                         : context_out_(b, symbol - addressed);
      for (int a = 0; a < base_actions_; ++a) row[symbol * base_actions_ + a] = row[a] + z;
    }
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
