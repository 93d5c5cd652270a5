#include "learner/torch_actor.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <string>
#include <utility>

#include "learner/fused_ops.h"
#include "policies/actor.h"

namespace marla {
namespace {

DenseLayer ExportLinear(const torch::nn::Linear& linear, DenseLayer::Activation activation) {
  const auto weight = linear->weight.detach().contiguous();
  const auto bias = linear->bias.detach().contiguous();
  return MakeDenseLayer(static_cast<int>(weight.size(1)), static_cast<int>(weight.size(0)), weight.data_ptr<float>(),
                        bias.data_ptr<float>(), activation);
}

}  // namespace

torch::nn::Linear MakeLinear(int inputs, int outputs, bool orthogonal, double gain) {
  torch::nn::Linear linear(inputs, outputs);
  if (orthogonal) {
    torch::NoGradGuard no_grad;
    torch::nn::init::orthogonal_(linear->weight, gain);
    linear->bias.zero_();
  }
  return linear;
}

TorchActorImpl::TorchActorImpl(const EnvSpec& spec, const PpoConfig& ppo)
    : equivariant_(ppo.actor() == PERMUTATION_EQUIVARIANT || ppo.actor() == RECURRENT_EQUIVARIANT),
      peer_counts_(spec.messages == LAST_ACTION && spec.peer_sample_counts),
      peer_evidence_(spec.observes_peer_evidence()),
      num_processes_(spec.num_processes),
      peers_(spec.messages != NONE && spec.messages != LEARNED_SYMBOLS ? spec.num_agents - 1 : 0),
      peer_width_(spec.observation_width_per_peer()),
      observation_size_(spec.observation_size()),
      num_actions_(spec.num_actions()),
      symbols_(spec.learned_symbols()),
      base_actions_(spec.base_actions()),
      symbol_peers_(spec.messages == LEARNED_SYMBOLS ? spec.num_agents - 1 : 0),
      process_kinds_(equivariant_ && ppo.symbols_name_processes() ? MessageProcessKinds(symbols_, num_processes_) : 0),
      symbol_sets_(spec.messages == LEARNED_SYMBOLS && spec.peer_sample_counts ? 2 : 1),
      own_sample_(spec.own_last_sample),
      symbol_inputs_(symbol_peers_ * symbol_sets_ * (symbols_ - process_kinds_ * num_processes_)) {
  const bool orthogonal = ppo.orthogonal_init();
  int width = equivariant_ ? EquivariantFirstLayerInputs(peers_, peer_counts_, peer_evidence_, symbol_inputs_,
                                                         symbol_peers_ * symbol_sets_ * process_kinds_, own_sample_)
                           : observation_size_;
  auto add = [&](int outputs, double gain) {
    const std::string name =
        equivariant_ ? "layer" + std::to_string(layers_.size()) : std::to_string(2 * layers_.size());
    layers_.push_back(register_module(name, MakeLinear(width, outputs, orthogonal, gain)));
  };
  for (int h : ppo.actor_hidden()) {
    add(h, std::sqrt(2.0));
    width = equivariant_ ? 3 * h : h;
  }
  if (!equivariant_) {
    add(num_actions_, 0.01);
    return;
  }
  const bool learned = base_actions_ == 2 * num_processes_;
  declare_from_posterior_ = learned && ppo.declare_from_posterior();
  const int last_hidden = ppo.actor_hidden(ppo.actor_hidden_size() - 1);
  add((learned ? 2 : 1) + process_kinds_, 0.01);
  const int head_inputs = 2 * last_hidden + EquivariantGlobalFeatures(peers_, peer_evidence_, symbol_inputs_);
  if (!learned) stop_head_ = register_module("stop_head", MakeLinear(head_inputs, 1, orthogonal, 0.01));
  if (symbols_ > 1)
    message_head_ = register_module(
        "message_head", MakeLinear(head_inputs, symbols_ - process_kinds_ * num_processes_, orthogonal, 0.01));
  if (ppo.actor() == RECURRENT_EQUIVARIANT) {
    // LibTorch's GRU initialisation (uniform in ±1/sqrt(H)). With orthogonal_init the input
    // weights and both biases start at zero instead: the state then stays 0 until training moves
    // them (n = tanh(0) at h = 0), so the untrained actor is the feed-forward one (the later
    // layers read x + h) and the memory grows from the gradient through n.
    const int units = ppo.actor_hidden(0);
    memory_input_ = register_module("memory_input", torch::nn::Linear(3 * units, 3 * units));
    memory_hidden_ = register_module("memory_hidden", torch::nn::Linear(units, 3 * units));
    torch::NoGradGuard no_grad;
    const double bound = 1.0 / std::sqrt(static_cast<double>(units));
    for (auto* layer : {&memory_input_, &memory_hidden_}) {
      (*layer)->weight.uniform_(-bound, bound);
      (*layer)->bias.uniform_(-bound, bound);
    }
    if (orthogonal) {
      memory_input_->weight.zero_();
      memory_input_->bias.zero_();
      memory_hidden_->bias.zero_();
    }
  }
}

SequenceLayout SequenceLayout::FromLengths(const std::vector<int64_t>& lengths) {
  const int64_t n = static_cast<int64_t>(lengths.size());
  std::vector<int64_t> starts(n), order(n);
  int64_t rows = 0;
  for (int64_t j = 0; j < n; ++j) starts[j] = rows, rows += lengths[j];
  std::iota(order.begin(), order.end(), int64_t{0});
  std::stable_sort(order.begin(), order.end(), [&](int64_t a, int64_t b) { return lengths[a] > lengths[b]; });
  SequenceLayout layout;
  layout.lengths = lengths;
  layout.order_list = order;
  std::vector<int64_t> gather, scatter(rows);
  gather.reserve(rows);
  for (int64_t t = 0; n > 0 && t < lengths[order[0]]; ++t) {
    int64_t active = 0;
    while (active < n && lengths[order[active]] > t) {
      scatter[starts[order[active]] + t] = static_cast<int64_t>(gather.size());
      gather.push_back(starts[order[active]] + t);
      ++active;
    }
    layout.active.push_back(active);
  }
  auto tensor = [](const std::vector<int64_t>& v) {
    return torch::from_blob(const_cast<int64_t*>(v.data()), {static_cast<int64_t>(v.size())}, torch::kInt64).clone();
  };
  layout.gather = tensor(gather);
  layout.scatter = tensor(scatter);
  layout.order = tensor(order);
  return layout;
}

std::vector<int64_t> SequenceLayout::TrajectoryLengths(const uint8_t* last, int64_t n) {
  std::vector<int64_t> lengths;
  int64_t length = 0;
  for (int64_t i = 0; i < n; ++i) {
    ++length;
    if (last[i] || i + 1 == n) lengths.push_back(length), length = 0;
  }
  return lengths;
}

ActorInputs ActorInputs::Rows(const torch::Tensor& index) const {
  auto rows = [&](const torch::Tensor& t) { return t.defined() ? t.index_select(0, index) : t; };
  return {rows(observation), rows(own), rows(context), rows(global), rows(log_posterior)};
}

torch::Tensor TorchActorImpl::forward(const torch::Tensor& obs) { return Forward(Prepare(obs)); }

ActorInputs TorchActorImpl::Prepare(const torch::Tensor& obs) const {
  torch::NoGradGuard no_grad;  // nothing here depends on a parameter
  if (equivariant_) return EquivariantInputs(obs);
  ActorInputs in;
  in.observation = obs;
  return in;
}

ActionLogits TorchActorImpl::ForwardHeads(const ActorInputs& in) {
  if (recurrent()) {
    const SequenceLayout singletons = SequenceLayout::FromLengths(std::vector<int64_t>(in.own.size(0), 1));
    return EquivariantForward(in, &singletons);
  }
  if (equivariant_) return EquivariantForward(in);
  torch::Tensor x = in.observation;
  for (size_t l = 0; l + 1 < layers_.size(); ++l) x = DenseTanh(x, layers_[l]->weight, layers_[l]->bias);
  return {layers_.back()->forward(x), {}};
}

ActorInputs TorchActorImpl::EquivariantInputs(const torch::Tensor& obs) const {
  const int m = num_processes_;
  const auto p = obs.slice(1, 0, m);
  const auto top = p.amax(1, true);
  std::vector<torch::Tensor> features = {p, (p.clamp_min(1e-12).log() - top.clamp_min(1e-12).log()) / 10.0};
  std::vector<torch::Tensor> global = {top, (1.0 - top).clamp_min(1e-7).log() / 10.0};
  for (int j = 0; j < peers_; ++j) {
    const int64_t base = m + static_cast<int64_t>(j) * peer_width_;
    const auto msg = obs.slice(1, base, base + m);
    const auto stopped = obs.slice(1, base + m, base + m + 1);
    features.push_back(msg * (1.0 - stopped));
    features.push_back(msg * stopped);
    if (peer_counts_) features.push_back(obs.slice(1, base + m + 1, base + 2 * m + 1));
    global.push_back(stopped);
  }
  if (peer_evidence_) {
    // Just before the own-sample pair (under LEARNED_SYMBOLS: env.pooled_code_view's view).
    const int64_t base = observation_size_ - (own_sample_ ? 3 : 1) * m;
    const auto ev = obs.slice(1, base, base + m);
    const auto z = p.clamp_min(1e-12).log() + 10.0 * ev;
    const auto centred = z - z.amax(1, true);
    // As the Eigen actor: 1 - q* = rest / (1 + rest), rest the mass of all but the first top.
    const auto others = torch::ones_like(z).scatter(1, z.argmax(1, true), 0.0);
    const auto rest = (centred.exp() * others).sum(1, true);
    features.push_back(ev);
    features.push_back(centred / 10.0);
    global.push_back(1.0 / (1.0 + rest));
    global.push_back((rest / (1.0 + rest)).clamp_min(1e-7).log() / 10.0);
  }
  // Received symbols (each set: this round's one-hot, then the counts): r M + i (r < R) a
  // feature of process i, the others global.
  for (int j = 0; j < symbol_peers_; ++j) {
    for (int set = 0; set < symbol_sets_; ++set) {
      const int64_t base = m + static_cast<int64_t>(j) * peer_width_ + static_cast<int64_t>(set) * symbols_;
      for (int r = 0; r < process_kinds_; ++r) features.push_back(obs.slice(1, base + r * m, base + (r + 1) * m));
      global.push_back(obs.slice(1, base + process_kinds_ * m, base + symbols_));
    }
  }
  if (own_sample_) {
    features.push_back(obs.slice(1, observation_size_ - 2 * m, observation_size_ - m));
    features.push_back(obs.slice(1, observation_size_ - m, observation_size_));
  }
  ActorInputs in;
  in.own = torch::stack(features, 2);  // [B, M, F]
  in.global = torch::cat(global, 1);   // [B, G]
  in.context = torch::cat({in.own.mean(1), in.global}, 1);
  if (declare_from_posterior_) in.log_posterior = p.clamp_min(1e-12).log();
  return in;
}

ActionLogits TorchActorImpl::ForwardSequenceHeads(const ActorInputs& inputs, const SequenceLayout& layout,
                                                  const torch::Tensor& initial, int64_t chunk,
                                                  torch::Tensor* chunk_states) {
  TORCH_CHECK(recurrent(), "TorchActor::ForwardSequences: the actor has no memory");
  TORCH_CHECK(chunk_states == nullptr || chunk > 0, "TorchActor::ForwardSequences: chunk states need a chunk length");
  // The whole network runs on the rows step by step (the GRU's order) and only the logits go
  // back to the rows' order: one reordering of small tensors each way.
  return EquivariantForward(inputs.Rows(layout.gather), &layout, initial, chunk, chunk_states).Rows(layout.scatter);
}

torch::Tensor TorchActorImpl::Memory(const torch::Tensor& x, const torch::Tensor& context, const SequenceLayout& layout,
                                     const torch::Tensor& initial, int64_t chunk, torch::Tensor* chunk_states) {
  const auto gates_input = PerProcessLinear(x, context, memory_input_->weight, memory_input_->bias);  // [R, M, 3H]
  const int64_t sequences = layout.order.size(0), m = x.size(1), units = x.size(2);
  torch::Tensor h =
      initial.defined() ? initial.index_select(0, layout.order) : torch::zeros({sequences, m, units}, x.options());
  std::vector<torch::Tensor> after, kept;
  std::vector<int64_t> kept_offset;  // where the states of step k * chunk start among the kept ones
  int64_t offset = 0, kept_rows = 0;
  for (size_t t = 0; t < layout.active.size(); ++t) {
    const int64_t active = layout.active[t];
    h = h.narrow(0, 0, active);
    if (chunk_states && static_cast<int64_t>(t) % chunk == 0) {
      kept.push_back(h);
      kept_offset.push_back(kept_rows);
      kept_rows += active;
    }
    const int64_t rows = active * m;
    const auto gi = gates_input.narrow(0, offset, active).reshape({rows, 3 * units});
    const auto gh = torch::addmm(memory_hidden_->bias, h.reshape({rows, units}), memory_hidden_->weight.t());
    h = GruCell(gi, gh, h.reshape({rows, units})).view({active, m, units});
    after.push_back(h);
    offset += active;
  }
  if (chunk_states) {
    // Sequence j's state before its step k * chunk sits at kept_offset[k] + j's rank among the
    // sequences (longest first): listed sequence by sequence, chunk by chunk.
    std::vector<int64_t> rank(layout.lengths.size()), index;
    for (size_t r = 0; r < layout.order_list.size(); ++r) rank[layout.order_list[r]] = static_cast<int64_t>(r);
    for (size_t j = 0; j < layout.lengths.size(); ++j) {
      for (int64_t k = 0; k * chunk < layout.lengths[j]; ++k) index.push_back(kept_offset[k] + rank[j]);
    }
    *chunk_states = torch::cat(kept, 0).index_select(0, torch::tensor(index, torch::kInt64));
  }
  return torch::cat(after, 0);
}

ActionLogits TorchActorImpl::EquivariantForward(const ActorInputs& in, const SequenceLayout* layout,
                                                const torch::Tensor& initial, int64_t chunk,
                                                torch::Tensor* chunk_states) {
  torch::Tensor own = in.own, context = in.context;
  for (size_t l = 0; l + 1 < layers_.size(); ++l) {
    PerProcessLayerOutput out = PerProcessTanhLayer(own, context, layers_[l]->weight, layers_[l]->bias);
    own = std::move(out.hidden);
    context = std::move(out.pooled);
    if (l == 0 && layout != nullptr) {
      own = own + Memory(own, context, *layout, initial, chunk, chunk_states);
      context = torch::cat({own.mean(1), std::get<0>(own.max(1))}, 1);
    }
  }
  const auto head = PerProcessLinear(own, context, layers_.back()->weight, layers_.back()->bias);  // [B, M, 1 or 2]
  const auto head_inputs = torch::cat({context, in.global}, 1);
  torch::Tensor base;
  if (!stop_head_) {
    const auto declare = head.select(2, 1);
    base = torch::cat({head.select(2, 0), declare_from_posterior_ ? declare + in.log_posterior : declare}, 1);
  } else {
    base = torch::cat({head.select(2, 0), stop_head_->forward(head_inputs)}, 1);
  }
  if (!message_head_) return {base, {}};
  // Action symbol * A + a: logit(a) + logit(symbol), the two chosen independently.
  // [B, S]: symbol r M + i (r < R) from the per-process head at i, the rest from the message head.
  auto symbols = message_head_->forward(head_inputs);
  if (process_kinds_ > 0) {
    const int64_t base_outputs = head.size(2) - process_kinds_;
    const auto addressed = head.slice(2, base_outputs, head.size(2)).transpose(1, 2).reshape({head.size(0), -1});
    symbols = torch::cat({addressed, symbols}, 1);
  }
  return {base, symbols};
}

void TorchActorImpl::SetStopBias(double bias) {
  torch::NoGradGuard no_grad;
  if (!equivariant_) {
    for (int symbol = 0; symbol < symbols_; ++symbol) {
      const int64_t base = static_cast<int64_t>(symbol) * base_actions_;
      layers_.back()->bias.slice(0, base + num_processes_, base + base_actions_).fill_(bias);
    }
  } else if (stop_head_) {
    stop_head_->bias.fill_(bias);
  } else {
    layers_.back()->bias[1].fill_(bias);
  }
}

ActorWeights TorchActorImpl::Export() const {
  ActorWeights w;
  w.set_observation_size(observation_size_);
  w.set_num_actions(num_actions_);
  for (size_t l = 0; l < layers_.size(); ++l) {
    *w.add_layer() = ExportLinear(layers_[l], l + 1 == layers_.size() ? DenseLayer::LINEAR : DenseLayer::TANH);
  }
  if (equivariant_) {
    w.set_kind(recurrent() ? RECURRENT_EQUIVARIANT : PERMUTATION_EQUIVARIANT);
    if (recurrent()) {
      *w.mutable_memory_input() = ExportLinear(memory_input_, DenseLayer::LINEAR);
      *w.mutable_memory_hidden() = ExportLinear(memory_hidden_, DenseLayer::LINEAR);
    }
    w.set_num_processes(num_processes_);
    if (peer_counts_ || symbol_sets_ > 1) w.set_peer_sample_counts(true);
    if (peer_evidence_) w.set_peer_evidence(true);
    if (own_sample_) w.set_own_last_sample(true);
    if (declare_from_posterior_) w.set_declaration_log_posterior(true);
    if (stop_head_) *w.mutable_stop_head() = ExportLinear(stop_head_, DenseLayer::LINEAR);
    if (message_head_) {
      w.set_message_symbols(symbols_);
      if (process_kinds_ > 0) w.set_message_process_kinds(process_kinds_);
      *w.mutable_message_head() = ExportLinear(message_head_, DenseLayer::LINEAR);
    }
  }
  return w;
}

}  // namespace marla
