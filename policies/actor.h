// ActorNetwork: the shared actor (observation -> logits) evaluated with Eigen, batched, with no
// LibTorch dependency, so rollout workers and deployed agents stay light.
//
// Two kinds (proto/marla/config.proto ActorKind): an MLP on the observation, or a
// permutation-equivariant network applied to every process with shared weights. Its inputs,
// with p the agent's posterior, p* = max_i p_i, and for each peer j the message one-hot msg_j
// and stop flag s_j (the observation layout of EnvSpec):
//   per process i (kProcessFeatures): p_i, (ln max(p_i, 1e-12) − ln max(p*, 1e-12)) / 10, and
//     per peer msg_j[i] (1 − s_j) (j samples i) and msg_j[i] s_j (j declared i), and with
//     peer_sample_counts j's count feature for i as the observation holds it;
//     and with peer_evidence (under LEARNED_SYMBOLS: env.pooled_code_view's view, the slot read
//     alike) the evidence e_i (the observation's nats / 10) and the combined
//     log belief (z_i − max_k z_k) / 10, z_i = ln max(p_i, 1e-12) + 10 e_i; last, with
//     own_last_sample, the observation's pair for i (sampled last, the sample's ratio);
//   global (kGlobalFeatures): p*, ln max(1 − p*, 1e-7) / 10, per peer s_j, and with
//     peer_evidence the combined top probability q* = 1 / Σ_k exp(z_k − max z) and
//     ln max(1 − q*, 1e-7) / 10.
// Under LEARNED_SYMBOLS the received symbols' one-hots (and with peer_sample_counts their counts)
// are global features, except that with message_process_kinds R > 0 a symbol r M + i's slot is a
// feature of process i; the symbols' logits
// are the message head's (on the stop head's inputs) and, for r M + i, the per-process head's
// output at i.
// Under LEARNED declarations with declaration_log_posterior, each "declare i" logit also gets
// ln max(p_i, 1e-12): the declaration given a stop starts from the agent's posterior.
// Layer 0 sees [f_i, mean_k f_k, g]; every later layer and the per-process head see
// [h_i, mean_k h_k, max_k h_k]; the stop head sees [mean_k h_k, max_k h_k, g]. The learner's
// LibTorch module computes the same (a test holds them within 1e-5).
//
// RECURRENT_EQUIVARIANT: after layer 0, a GRU cell with shared weights maps each process's
// [x_i, mean_k x_k, max_k x_k] and its previous state h_i to h_i' (proto/marla/policy.proto
// ActorWeights.memory_input), and the later layers read x_i + h_i' where they would read x_i
// (a residual memory: with h' = 0 it is the feed-forward actor). The state
// is the caller's: memory_size() floats per row, zeros at the start of an agent's episode,
// passed to Logits and overwritten there with the state after the step.
//
// FromProto checks everything a weights message could get wrong (layer chaining, byte sizes,
// finite values, limits) and throws WeightsError naming the problem; a network that was built
// is always safe to evaluate. It calls KeepLargeBuffersOnTheHeap (process/heap.h): the layers'
// buffers are resized whenever the number of rows changes, which with glibc's defaults faults
// their pages in again each time.
#ifndef MARLA_POLICIES_ACTOR_H_
#define MARLA_POLICIES_ACTOR_H_

#include <Eigen/Core>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "marla/policy.pb.h"

namespace marla {

class WeightsError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

inline constexpr int kMaxLayerWidth = 8192;
inline constexpr int kMaxLayers = 16;

// Input widths of the permutation-equivariant actor for `peers` = K − 1 message senders
// (0 without messages and under LEARNED_SYMBOLS), with or without the peers' sample counts in
// the observation. Under LEARNED_SYMBOLS, with R kinds of symbol about one process
// (ActorWeights.message_process_kinds) and C sets of slots per peer (1, or 2 with
// peer_sample_counts: the one-hot, then the counts): `symbol_features` = (K − 1) C R
// per-process features, after the others, peer j's set c kind r at (j C + c) R + r, its slot
// r M + i; and `symbol_inputs` = (K − 1) C (2^B − R M) global features after the others, peer
// j's set c slots from R M on (all of them with R = 0).
// With `own_sample` (env.own_last_sample) the last two per-process features are the observation's
// own-last-sample pair of the process.
inline int EquivariantProcessFeatures(int peers, bool counts, bool evidence, int symbol_features = 0,
                                      bool own_sample = false) {
  return 2 + (counts ? 3 : 2) * peers + (evidence ? 2 : 0) + symbol_features + (own_sample ? 2 : 0);
}
inline int EquivariantGlobalFeatures(int peers, bool evidence, int symbol_inputs = 0) {
  return 2 + peers + (evidence ? 2 : 0) + symbol_inputs;
}
inline int EquivariantFirstLayerInputs(int peers, bool counts, bool evidence, int symbol_inputs = 0,
                                       int symbol_features = 0, bool own_sample = false) {
  return 2 * EquivariantProcessFeatures(peers, counts, evidence, symbol_features, own_sample) +
         EquivariantGlobalFeatures(peers, evidence, symbol_inputs);
}
// R for 2^B symbols over M processes: floor((2^B − 1) / M), so one symbol at least is about no
// process. The only R an actor's weights may give besides 0.
inline int MessageProcessKinds(int symbols, int processes) { return symbols > 1 ? (symbols - 1) / processes : 0; }

class ActorNetwork {
 public:
  using RowMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

  static ActorNetwork FromProto(const ActorWeights& weights);

  int observation_size() const { return observation_size_; }
  bool equivariant() const { return equivariant_; }
  int num_actions() const { return num_actions_; }
  uint64_t policy_version() const { return policy_version_; }
  // Floats of state per row a recurrent actor carries from step to step (M x its GRU's units);
  // 0 for the actors without memory.
  int memory_size() const { return num_processes_ * memory_width_; }
  bool recurrent() const { return memory_width_ > 0; }

  // obs: batch rows of observation_size() floats (row-major). Writes batch x num_actions()
  // logits into `logits` (resized as needed; reuse it to avoid allocation). `memory`: batch rows
  // of memory_size() floats, each row's state before this step, replaced by its state after it;
  // required (non-null) when recurrent(), ignored otherwise (throws std::invalid_argument if
  // missing). A row's logits and state are the same bit for bit whatever else is in the batch,
  // so an agent acting alone (marla-agent) computes what the simulator's batch computes.
  void Logits(const float* obs, int batch, RowMatrix& logits, float* memory = nullptr) const;

 private:
  struct Layer {
    RowMatrix weight;    // outputs x inputs
    RowMatrix weight_t;  // inputs x outputs: what AffineRows reads (policies/dense_kernels.h)
    Eigen::RowVectorXf bias;
    bool tanh;
  };
  static Layer BuildLayer(const DenseLayer& layer, int inputs, const std::string& what);
  // batch x num_actions() logits, row-major, into `logits`.
  void MlpLogits(const float* obs, int batch, float* logits) const;
  void EquivariantLogits(const float* obs, int batch, float* logits, float* memory) const;
  // The GRU step on scratch_b_ (layer 0's output x, rows batch * M) with `context` its mean and
  // max: writes h' into `memory` and x + h' into scratch_b_.
  void MemoryStep(int batch, const RowMatrix& context, float* memory) const;
  // context_out_ = bias + [context, global_] W^T of a head over the pooled features, by
  // AffineRows, so each row's logits do not depend on how many rows are computed at once.
  void HeadRows(const Layer& head, const RowMatrix& context, int batch) const;
  // The first layer's per-process inputs into scratch_a_, its context into pooled_ and the
  // global features into global_.
  void EquivariantFeatures(const float* obs, int batch) const;

  int observation_size_ = 0, num_actions_ = 0;
  uint64_t policy_version_ = 0;
  std::vector<Layer> layers_;
  // PERMUTATION_EQUIVARIANT only.
  bool equivariant_ = false;
  int num_processes_ = 0, peers_ = 0, peer_width_ = 0;  // peer_width_: observation slots per peer
  bool peer_counts_ = false, peer_evidence_ = false, declaration_log_posterior_ = false, own_sample_ = false;
  Layer stop_head_;
  // LEARNED_SYMBOLS: the symbols (1 otherwise), the base actions (num_actions_ / symbols_), the
  // senders (K − 1), the kinds of symbol about one process (R), the sets of S slots per sender
  // (2 with peer_sample_counts), the received slots' global and per-process widths, and the head
  // of the symbols' logits that are about no process (symbols_ − R M).
  int symbols_ = 1, base_actions_ = 0, symbol_peers_ = 0, process_kinds_ = 0, symbol_sets_ = 1;
  int symbol_inputs_ = 0, symbol_features_ = 0;
  Layer message_head_;
  // RECURRENT_EQUIVARIANT: the GRU's units (0: no memory) and its two layers.
  int memory_width_ = 0;
  Layer memory_input_, memory_hidden_;
  mutable RowMatrix gates_input_, gates_hidden_, memory_out_;
  mutable RowMatrix scratch_a_, scratch_b_, global_, pooled_, context_out_, head_partial_;
  mutable std::vector<float> log_posterior_;  // ln max(p_i, 1e-12) of one sample
};

// Builds the message from row-major float arrays (used by the learner's export and tests).
DenseLayer MakeDenseLayer(int inputs, int outputs, const float* weight, const float* bias,
                          DenseLayer::Activation activation);

}  // namespace marla

#endif  // MARLA_POLICIES_ACTOR_H_
