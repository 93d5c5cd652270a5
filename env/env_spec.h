// EnvSpec: the validated, immutable description of one decentralized active hypothesis
// testing problem. It is built once from an EnvConfig (see config.h) and shared read-only by
// environments, policies and the evaluator.
//
// Action encoding (per agent, int32):
//   0 .. M-1            sample process i (legal only when i is in the agent's access set)
//   M                   stop; the declaration follows `declaration` (ARGMAX_POSTERIOR, NOT_MINE)
//   M + d, d in [0, M)  stop and declare process d (LEARNED only; replaces the single stop)
// Declarations are process ids 0 .. M-1, or kNotMine ("not in my area", NOT_MINE only).
// Under LEARNED_SYMBOLS an action is a pair: action = symbol * A + a, A = base_actions() the
// base action above and symbol in [0, 2^B) the one the agent sends this round (so a base
// action alone, as the classical rules write it, sends symbol 0).
//
// Message symbols (VecEnv::message_symbol), with L = message_levels() (1, or 2^Q under
// QUANTIZED_EVIDENCE):
//   b M + i, b in [0, L)  sampled process i, the sample in bin b (b = 0 under LAST_ACTION)
//   L M + d               declared process d
//   L M + M               declared "not mine"
// Under LEARNED_SYMBOLS the alphabet is the 2^B chosen symbols alone.
// Read them with the Symbol* helpers, never by their numbers.
#ifndef MARLA_ENV_ENV_SPEC_H_
#define MARLA_ENV_ENV_SPEC_H_

#include <algorithm>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "marla/config.pb.h"

namespace marla {

inline constexpr int32_t kNotMine = -1;
// Run lengths the peer-evidence increments distinguish (longer runs share the last).
inline constexpr int kPeerEvidenceMaxRun = 24;

// The peer-evidence increments behind env.peer_evidence: what a peer's staying on (or leaving)
// process i after a run of r samples of it says about i, in nats, for r = 1 .. kPeerEvidenceMaxRun
// (index r - 1). Fitted per scenario by playing aif (WithObservationModel,
// policies/observation_model.h); part of what an agent observes, so a checkpoint carries the
// ones its actor was trained on.
//
// Echo-aware models (env.peer_evidence_echo; the aif-echo rule) also hold echo_stay and
// echo_leave, [bin * kPeerEvidenceMaxRun + r - 1]: the increments of the events whose process
// the peer had itself read `bin` of from the reader's own sampling messages
// (PeerEvidenceEchoBin). The reader replays that from its own actions with stay/leave (its
// "mirror"), as its peers read it. Without them (empty) every event reads stay/leave.
struct PeerEvidenceModel {
  std::vector<double> stay, leave;
  std::vector<double> echo_stay, echo_leave;
  bool echo() const { return !echo_stay.empty(); }
};

// Echo bins of what a peer had read of a process from the reader (nats): below the first
// edge, between consecutive edges, at or above the last.
inline constexpr double kPeerEvidenceEchoEdges[] = {-1.0, -0.25, 0.25, 1.0, 2.0};
inline constexpr int kPeerEvidenceEchoBins = 6;
inline constexpr int kPeerEvidenceEchoTable = kPeerEvidenceEchoBins * kPeerEvidenceMaxRun;
inline int PeerEvidenceEchoBin(double read) {
  int bin = 0;
  while (bin < kPeerEvidenceEchoBins - 1 && read >= kPeerEvidenceEchoEdges[bin]) ++bin;
  return bin;
}

// Reads a peer's next sampled process `symbol`, given the process it was on (`previous`, -1
// before its first message) and the length of that run: updates both and returns the evidence
// increment about the process it was on (0 for its first message), that process in *judged
// (-1 when none), the event in *stay and the run-length index in *run_index.
inline double ReadPeerSample(const PeerEvidenceModel& increments, int symbol, int& previous, int& run, int* judged,
                             bool* stay, int* run_index) {
  *judged = previous;
  if (previous < 0) {
    previous = symbol;
    run = 1;
    return 0.0;
  }
  *stay = symbol == previous;
  *run_index = (run < kPeerEvidenceMaxRun ? run : kPeerEvidenceMaxRun) - 1;
  const double increment = *stay ? increments.stay[*run_index] : increments.leave[*run_index];
  run = *stay ? run + 1 : 1;
  previous = symbol;
  return increment;
}

// Echo-aware models: the increment of a peer's event (stay or leave, run index as ReadPeerSample
// gives it) about a process the peer had read `read` nats of from the reader.
inline double EchoIncrement(const PeerEvidenceModel& model, double read, bool stay, int run_index) {
  const size_t at = static_cast<size_t>(PeerEvidenceEchoBin(read)) * kPeerEvidenceMaxRun + run_index;
  return stay ? model.echo_stay[at] : model.echo_leave[at];
}

// Folds an agent's own sample of `process` into `mirror` (M values: what its peers have read of
// each process from it), as its peers read it: ReadPeerSample with stay/leave on its own run.
inline void MirrorOwnSample(const PeerEvidenceModel& model, int process, int& previous, int& run, double* mirror) {
  int judged = -1, run_index = 0;
  bool stay = false;
  const double increment = ReadPeerSample(model, process, previous, run, &judged, &stay, &run_index);
  if (judged >= 0) mirror[judged] += increment;
}

// The most levels pooled-code reads a symbol as (2^6: past it a level adds nothing measurable).
inline constexpr int kPooledCodeMaxLevels = 64;

struct EnvSpec {
  int num_processes = 10;  // M
  int num_agents = 2;      // K
  double anomaly_mean = 1.0;
  double noise_std = 1.5;
  double sampling_cost = 0.01;
  std::vector<double> terminal_cost;  // K + 1 values, J(number of wrong declarations)
  int horizon = 300;
  double horizon_penalty = 0.0;
  MessageScheme messages = LAST_ACTION;
  DeclarationRule declaration = ARGMAX_POSTERIOR;
  std::vector<std::vector<int>> access;  // per agent, sorted, distinct process ids
  std::vector<double> prior;             // M values, sum 1
  bool peer_sample_counts = false;       // LAST_ACTION or LEARNED_SYMBOLS (EnvConfig.peer_sample_counts)
  bool own_last_sample = false;          // EnvConfig.own_last_sample
  // QUANTIZED_EVIDENCE only (else 0): Q, the bits of each sample a message carries; the L - 1
  // bin edges in observation units, ascending; and per bin its log-likelihood ratio
  // ln P(bin | anomalous) / P(bin | normal), in nats.
  int evidence_bits = 0;
  int symbol_bits = 0;  // LEARNED_SYMBOLS only (else 0): B, EnvConfig.symbol_bits
  // LEARNED_SYMBOLS only: symbols are chosen in a second phase of the round, after the sample
  // (EnvConfig.symbols_after_sample; VecEnv::symbol_phase).
  bool symbols_after_sample = false;
  // EnvConfig.pooled_code_view (see has_pooled_code_view).
  bool pooled_code_view = false;
  std::vector<double> evidence_edges;
  std::vector<double> evidence_bin_llr;
  // LAST_ACTION only; see has_peer_evidence. Off here, on in a config (EnvConfig.peer_evidence).
  bool peer_evidence = false;
  // With peer_evidence: the scenario's own model is fitted echo-aware (EnvConfig.peer_evidence_echo).
  bool peer_evidence_echo = false;
  // EnvConfig.channel (any scheme but NONE): probability that one round's message on one link is
  // lost, and the rounds a delivered message is late.
  double channel_loss = 0.0;
  int channel_delay = 0;
  // The increments env.peer_evidence observes through (has_peer_evidence only): the scenario's
  // own fit (WithObservationModel) or a checkpoint's when its actor plays (SpecObservedBy,
  // evaluation/policy.h). A VecEnv is not made from a spec with peer evidence and no model.
  std::shared_ptr<const PeerEvidenceModel> peer_evidence_model;

  // Per agent, per process: may agent k sample process i? Row-major [k * M + i].
  std::vector<uint8_t> access_mask;

  int base_actions() const;  // M + 1, or 2M under LEARNED declarations
  int num_actions() const { return base_actions() * learned_symbols(); }
  int stop_action() const { return num_processes; }  // ARGMAX_POSTERIOR / NOT_MINE
  // LEARNED_SYMBOLS: the symbols an agent chooses from (1 under any other scheme), and the two
  // parts of an action.
  int learned_symbols() const { return messages == LEARNED_SYMBOLS ? 1 << symbol_bits : 1; }
  int32_t BaseAction(int32_t action) const { return action % base_actions(); }
  int32_t ActionSymbol(int32_t action) const { return action / base_actions(); }
  // The legal actions of symbols_after_sample's symbol phase (VecEnv::symbol_phase): every
  // symbol, with base action 0.
  bool IsSymbolPhaseAction(int32_t action) const {
    return action >= 0 && action < num_actions() && BaseAction(action) == 0;
  }
  bool can_sample(int agent, int process) const {
    return access_mask[static_cast<size_t>(agent) * num_processes + process] != 0;
  }
  // Slots of one peer in a received-message vector: one-hot of the process it sampled or
  // declared, plus a "has stopped" flag (a sample's bin is read into the peer evidence). Zero
  // under NONE.
  int message_width_per_peer() const;
  // Observation slots of one peer: its message, then (peer_sample_counts) the counts of its
  // messages received so far: under LAST_ACTION M, ln(1 + n) / ln(1 + horizon) of "sampled i";
  // under LEARNED_SYMBOLS 2^B, min(n, 50) / 10 of each symbol.
  int count_width_per_peer() const;
  int observation_width_per_peer() const;
  // Observation of one agent: normalised posterior (M) + what it received from its K-1 peers,
  // then (observes_peer_evidence) M peer-evidence values, then (own_last_sample) 2M values.
  int observation_size() const;
  // Does the channel lose or delay anything? (Without, every message arrives the next step.)
  bool imperfect_channel() const { return channel_loss > 0.0 || channel_delay > 0; }
  // The peer evidence read from sampling actions with a fitted model (env.peer_evidence).
  bool has_peer_evidence() const { return peer_evidence && messages == LAST_ACTION && num_agents > 1; }
  // The peer evidence read exactly from the bins of the samples received (QUANTIZED_EVIDENCE).
  bool has_quantized_evidence() const { return messages == QUANTIZED_EVIDENCE && num_agents > 1; }
  // The common view of pooled-code:P in the peer-evidence slot (EnvConfig.pooled_code_view).
  bool has_pooled_code_view() const {
    return pooled_code_view && messages == LEARNED_SYMBOLS && symbols_after_sample && num_agents > 1;
  }
  // The levels of a sample a pooled-code symbol is read as: min(2^B, kPooledCodeMaxLevels).
  int pooled_code_levels() const { return std::min(kPooledCodeMaxLevels, learned_symbols()); }
  // Does the observation end with M peer-evidence values (any kind)?
  bool observes_peer_evidence() const {
    return has_peer_evidence() || has_quantized_evidence() || has_pooled_code_view();
  }

  // The message alphabet (see the top of this file).
  int message_levels() const { return messages == QUANTIZED_EVIDENCE ? 1 << evidence_bits : 1; }
  int32_t SampleSymbol(int process, int bin) const { return bin * num_processes + process; }
  int32_t DeclarationSymbol(int32_t declared) const {
    return message_levels() * num_processes + (declared == kNotMine ? num_processes : declared);
  }
  // Symbols 0 .. symbol_bound() - 1 are in the alphabet (kNoMessage and the rest are not).
  int32_t symbol_bound() const {
    return messages == LEARNED_SYMBOLS ? learned_symbols() : (message_levels() + 1) * num_processes + 1;
  }
  // The process a sampling symbol names, or -1 for a declaration or nothing (or a learned symbol).
  int SymbolProcess(int32_t symbol) const {
    if (messages == LEARNED_SYMBOLS) return -1;
    return symbol >= 0 && symbol < message_levels() * num_processes ? symbol % num_processes : -1;
  }
  int SymbolBin(int32_t symbol) const { return symbol / num_processes; }  // a sampling symbol's bin
  // A declaration symbol's declaration as 0 .. M-1, or M for "not mine"; -1 for anything else.
  int SymbolDeclarationIndex(int32_t symbol) const {
    if (messages == LEARNED_SYMBOLS) return -1;
    const int32_t base = message_levels() * num_processes;
    return symbol >= base && symbol < symbol_bound() ? symbol - base : -1;
  }
  // The bin of an observed value (0 unless QUANTIZED_EVIDENCE).
  int EvidenceBin(double observation) const {
    int bin = 0;
    while (bin < static_cast<int>(evidence_edges.size()) && observation >= evidence_edges[bin]) ++bin;
    return bin;
  }
  // Centralised critic input: every agent's observation, zeros for stopped agents.
  int global_state_size() const { return num_agents * observation_size(); }
  // Distinct symbols one message can carry and the bits needed to send one (0 under NONE).
  int message_symbols() const;
  int message_bits() const;
  // True when some agent cannot sample every process.
  bool restricted() const;
  // Is declaration d by agent k correct when the anomaly is h?
  bool DeclarationCorrect(int agent, int32_t declaration, int anomaly) const;
  std::string Describe() const;
};

// What a belief (unnormalised weights w over the M processes, sum `sum`) says for agent k under
// the spec's declaration rule. The one place the rule is written: the env's own declarations
// and the classical policies both use it, so they break ties the same way (lowest id first).
struct BeliefSummary {
  double top_probability;  // posterior of the best declarable hypothesis
  int32_t declaration;     // that hypothesis: a process id, or kNotMine under NOT_MINE
  int best_accessible;     // accessible process with the largest weight
};
BeliefSummary SummarizeBelief(const EnvSpec& spec, int agent, const double* w, double sum);

// QUANTIZED_EVIDENCE with Q bits: the bin edges and each bin's log-likelihood ratio for samples
// N(mu, sigma^2) against N(0, sigma^2), into spec.evidence_edges and spec.evidence_bin_llr.
void SetEvidenceBins(EnvSpec& spec, int bits);
// The same with `levels` bins of equal mass under N(mu / 2, sigma^2), any number from 2 up
// (fusion-code's code, policies/classical_policies.cc); leaves spec.evidence_bits as it was.
void SetEvidenceLevels(EnvSpec& spec, int levels);

// Access sets of a preset layout for M processes and K agents (see Layout in config.proto).
std::vector<std::vector<int>> LayoutAccessSets(Layout layout, int num_processes, int num_agents);

}  // namespace marla

#endif  // MARLA_ENV_ENV_SPEC_H_
