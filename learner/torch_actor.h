// TorchActor: the shared actor as a LibTorch module, the training twin of policies/actor.h's
// ActorNetwork. Same kinds (MLP, PERMUTATION_EQUIVARIANT, RECURRENT_EQUIVARIANT), same features,
// same layer order;
// Export() writes the weights message ActorNetwork::FromProto reads, and a test holds the two
// within 1e-5 on random inputs.
//
// Private to learner/: this header includes torch/torch.h.
#ifndef MARLA_LEARNER_TORCH_ACTOR_H_
#define MARLA_LEARNER_TORCH_ACTOR_H_

#include <torch/torch.h>

#include <vector>

#include "env/env_spec.h"
#include "learner/action_logits.h"
#include "marla/config.pb.h"
#include "marla/policy.pb.h"

namespace marla {

// A Linear layer; with `orthogonal`, orthogonal weights of this gain and zero bias (else
// LibTorch's default init). The actor's and the critic's layers are all made here.
torch::nn::Linear MakeLinear(int inputs, int outputs, bool orthogonal, double gain);

// What the actor computes from an observation before its first layer, which its parameters do
// not change: computed once for a whole batch and then taken row by row for each minibatch.
// MLP: the observation. Equivariant: the per-process features, the first layer's context (their
// mean over the processes, then the global features), the global features again (for the stop
// head) and ln p_i of the declaration logits; the ones a kind does not use stay undefined.
struct ActorInputs {
  torch::Tensor observation;    // [B, observation_size], MLP
  torch::Tensor own;            // [B, M, F]
  torch::Tensor context;        // [B, F + G]
  torch::Tensor global;         // [B, G]
  torch::Tensor log_posterior;  // [B, M], with declare_from_posterior

  // The rows `index` (int64) of each defined tensor.
  ActorInputs Rows(const torch::Tensor& index) const;
};

// How a recurrent actor steps through rows that hold several agent trajectories (or chunks of
// them), each contiguous and in time order: the sequences longest first, so the ones still
// running at step t are a prefix of them.
struct SequenceLayout {
  torch::Tensor gather;         // [R] int64: the rows step by step (step 0 of each sequence, then step 1, ...)
  torch::Tensor scatter;        // [R] int64: gather's inverse, back to the rows' order
  torch::Tensor order;          // [N] int64: the sequences, longest first
  std::vector<int64_t> active;  // per step t: how many sequences are longer than t
  std::vector<int64_t> lengths, order_list;  // each sequence's length; `order` as a list

  // Sequence j holds the `lengths[j]` rows after those of sequences 0 .. j - 1.
  static SequenceLayout FromLengths(const std::vector<int64_t>& lengths);
  // The lengths of the agent trajectories of a batch's `last` flags (n rows).
  static std::vector<int64_t> TrajectoryLengths(const uint8_t* last, int64_t n);
};

class TorchActorImpl : public torch::nn::Module {
 public:
  // ppo.actor picks the kind, ppo.actor_hidden the hidden widths (validated config).
  TorchActorImpl(const EnvSpec& spec, const PpoConfig& ppo);

  // obs [B, observation_size] -> logits [B, num_actions] (unmasked). The same as
  // Forward(Prepare(obs)). A recurrent actor reads each row as the first step of an episode.
  torch::Tensor forward(const torch::Tensor& obs);
  ActorInputs Prepare(const torch::Tensor& obs) const;
  torch::Tensor Forward(const ActorInputs& inputs) { return ForwardHeads(inputs).Joint(); }
  // The same logits as its heads give them: factored for the equivariant actor under
  // LEARNED_SYMBOLS (learner/action_logits.h).
  ActionLogits ForwardHeads(const ActorInputs& inputs);

  // Recurrent actors: the logits of rows laid out as `layout` says, each sequence starting from
  // its row of `initial` ([N, M, H], in the sequences' order; undefined: zeros). With
  // `chunk_states`, also the state before each chunk of `chunk` steps: sequence by sequence,
  // before steps 0, chunk, 2 chunk, ... of each ([C, M, H]).
  torch::Tensor ForwardSequences(const ActorInputs& inputs, const SequenceLayout& layout, const torch::Tensor& initial,
                                 int64_t chunk = 0, torch::Tensor* chunk_states = nullptr) {
    return ForwardSequenceHeads(inputs, layout, initial, chunk, chunk_states).Joint();
  }
  ActionLogits ForwardSequenceHeads(const ActorInputs& inputs, const SequenceLayout& layout,
                                    const torch::Tensor& initial, int64_t chunk = 0,
                                    torch::Tensor* chunk_states = nullptr);
  bool recurrent() const { return static_cast<bool>(memory_input_); }
  // Whether ForwardHeads gives factored logits (the equivariant actor under LEARNED_SYMBOLS).
  bool factored() const { return static_cast<bool>(message_head_); }

  // Sets the output bias of the stop actions (the stop logit, or every "declare m" logit).
  void SetStopBias(double bias);

  // Whether the "declare i" logits carry ln p_i (equivariant, LEARNED, declare_from_posterior):
  // then the M declarations together stop like one action.
  bool declares_from_posterior() const { return declare_from_posterior_; }

  // The weights message, policy_version left unset.
  ActorWeights Export() const;

 private:
  ActorInputs EquivariantInputs(const torch::Tensor& obs) const;
  // With a layout (recurrent actors; `in` then holds the rows step by step, layout.gather's
  // order), the GRU runs over it after layer 0, and the logits come in that order too.
  ActionLogits EquivariantForward(const ActorInputs& in, const SequenceLayout* layout = nullptr,
                                  const torch::Tensor& initial = {}, int64_t chunk = 0,
                                  torch::Tensor* chunk_states = nullptr);
  // The GRU over layer 0's output x [R, M, H] and its pooled context [R, 2H], rows step by step.
  torch::Tensor Memory(const torch::Tensor& x, const torch::Tensor& context, const SequenceLayout& layout,
                       const torch::Tensor& initial, int64_t chunk, torch::Tensor* chunk_states);

  bool equivariant_, peer_counts_, peer_evidence_, declare_from_posterior_ = false;
  int num_processes_, peers_, peer_width_, observation_size_, num_actions_;
  // LEARNED_SYMBOLS: symbols an agent chooses from (1 otherwise), base actions, the senders
  // (K − 1), the equivariant actor's kinds of symbol about one process (R, ppo.symbols_name_processes)
  // the sets of S slots per sender (2 with peer_sample_counts: one-hot, counts) and the received
  // slots that are its global features (policies/actor.h).
  int symbols_, base_actions_, symbol_peers_, process_kinds_, symbol_sets_;
  bool own_sample_;  // env.own_last_sample: the observation's last 2M values (policies/actor.h)
  int symbol_inputs_;
  // MLP: hidden layers then the output layer, registered as "0", "2", ... like the
  // torch::nn::Sequential of earlier checkpoints (Tanh took the odd indices), so they load.
  // Equivariant: per-process hidden layers then the per-process head.
  std::vector<torch::nn::Linear> layers_;
  torch::nn::Linear stop_head_{nullptr};     // equivariant with a single stop action only
  torch::nn::Linear message_head_{nullptr};  // equivariant under LEARNED_SYMBOLS: the symbols' logits
  torch::nn::Linear memory_input_{nullptr}, memory_hidden_{nullptr};  // RECURRENT_EQUIVARIANT: the GRU
};
TORCH_MODULE(TorchActor);

}  // namespace marla

#endif  // MARLA_LEARNER_TORCH_ACTOR_H_
