// aif:P, "action inference": fusion:P plus what a peer's sampling actions reveal of its belief.
//
// Under LAST_ACTION an agent sees, each step, which process each peer sampled. A peer that
// samples where its belief points tells by staying on process i that its last sample of i was
// good for i, and by leaving that it was bad, and the longer its run on i, the more a leave
// means. So each observed event (stay or leave, after a run of r samples of i) adds a
// log-likelihood increment to the agent's peer evidence about i; a peer's declaration is folded
// in as fusion does. The agent stops when its own log-likelihood plus the peer evidence gives
// some declarable hypothesis probability P, declares it, and otherwise samples the argmax of its
// own log-likelihood plus kappa times the peer evidence (on its accessible processes).
//
// On a lossy or late channel (env.channel) it reads only what it received: a round with nothing
// from a peer adds nothing, and the peer's next sample that arrives is read against the last
// one that did (i, lost, i is one stay). Since the increments are fitted on the scenario's own
// channel, they price such bridged events at what they are worth there. (Restarting the run
// after every gap instead, so that no event spans one, measured worse: on
// deploy/configs/lossy-channel.textproto, seed 1001, 20,000 episodes, aif:0.95 scored
// 0.8171 ± 0.0093 that way and 0.7916 ± 0.0090 bridged; fusion:0.9 0.8141 ± 0.0088.) A
// declaration is folded in when it first arrives (it is resent every round).
//
// The increments are fitted, never hand-set: log P(event | i anomalous, r) − log P(event | i
// normal, r) (Laplace-smoothed counts, runs longer than kMaxRun pooled), measured on episodes of
// seeds of its own played by a team running the rule itself, shrunk by lambda, for kFitRounds
// rounds starting from zero increments (fusion), at construction. Shrinking matters: each
// agent's actions soon reflect what it read from the other, which the other then reads back as
// new evidence (echo); unshrunk increments make both agents pile onto each other's guesses.
// Fitting reads the true anomaly of its own simulated episodes, never of the episodes it is
// then evaluated on. Construction costs about kFitEpisodes x kFitRounds episodes.
//
// aif-echo:P reads the echo instead of only shrinking it. Each agent replays what its peers
// have read from its own sampling messages (they read them as it reads theirs), so it knows, for
// each process, how much of a peer's belief about it came from itself. A peer's stay or leave is
// then read with increments fitted on the events of that amount's bin alone: a peer that stays
// on a process this agent has been telling it about says less about the peer's own samples than
// one that stays where this agent said nothing. The replay assumes every message arrived; on a
// lossy channel the fitted bins price the difference.
//
// Under QUANTIZED_EVIDENCE a peer's sampling message also carries the bin of the value it saw:
// aif folds each bin in exactly (as fusion does) and reads the actions as above, with increments
// fitted on that scheme's own play (they price what the actions add to the bins).
#ifndef MARLA_POLICIES_AIF_POLICY_H_
#define MARLA_POLICIES_AIF_POLICY_H_

#include <memory>
#include <string>
#include <vector>

#include "env/env_spec.h"
#include "evaluation/policy.h"

namespace marla {

inline constexpr int kAifMaxRun = kPeerEvidenceMaxRun;
inline constexpr int kAifFitRounds = 3;
inline constexpr int kAifFitEpisodes = 20000;
inline constexpr int kAifEchoBins = kPeerEvidenceEchoBins;
inline constexpr int kAifEchoTable = kPeerEvidenceEchoTable;

struct AifParameters {
  double p = 0.9;      // stopping threshold on the combined belief
  double lambda = -1;  // shrinkage of the fitted increments; < 0: DefaultAifLambda
  double kappa = 0.6;  // weight of the peer evidence in the sampling choice
  // aif-echo: a peer's event about process i is read with increments fitted on the events of
  // its echo bin, the bin of what the peer had itself read of i from this agent's messages
  // (PeerEvidenceEchoBin).
  bool echo = false;
};

// Increments in nats for run lengths 1 .. kAifMaxRun (index r - 1; the last pools longer runs),
// with the echo tables for aif-echo: the rule's own, and what env.peer_evidence observes through.
using AifIncrements = PeerEvidenceModel;

// The shrinkage used unless one is given: 0.7 for two agents, 0.35 for more (each agent's
// actions then echo through more peers). Chosen on M = 10, c = 0.01, seed 777 episodes: K = 2
// did best near 0.6-0.7; K = 3 and 4 did best at 0.35 of {0.23, 0.35, 0.4-0.49, 0.7}.
//
// aif-echo reads the echo rather than only shrinking it, so it needs less shrinkage with more
// agents: 0.45 for K > 2 (of 0.25, 0.4, 0.5 and 0.7 at P = 0.95 on M = 10, c = 0.01, 50,000
// episodes of seeds 1 and 2: 0.5 did best at K = 3, 0.4 at K = 4; 0.25 and 0.7 were worse than
// aif).
//
// Under QUANTIZED_EVIDENCE the bins already carry most of what a peer's actions would tell, so
// the actions are worth less: 0.3 for K = 2 (of 0.1, 0.2, 0.3 and 0.45 at P = 0.97, kappa 0.6,
// 1 bit, M = 10, c = 0.01, 5,000 episodes of seed 7: 0.3 did best, 0.1 was level with fusion),
// 0.15 for K > 2 (of 0.1, 0.15 and 0.2 at K = 3, 10,000 episodes of seed 7, aif and aif-echo:
// 0.15 did best; 0.3 was 0.035 worse than fusion on seed 1001).
double DefaultAifLambda(const EnvSpec& spec, bool echo = false);

// Fits the increments for `spec` as the header says.
AifIncrements FitAifIncrements(const EnvSpec& spec, const AifParameters& parameters);
// The increments behind env.peer_evidence: fitted with the default parameters at P = 0.95,
// echo-aware when spec.peer_evidence_echo, once per scenario and process (thread-safe). The scenario's own observation
// model: training observes through it, and a checkpoint records it (`ObservationModelOf`).
const AifIncrements& PeerEvidenceIncrements(const EnvSpec& spec);

// "aif:P" or "aif:P:LAMBDA:KAPPA" (P in (0, 1), lambda in [0, 2], kappa in [0, 2]), and the
// same with "aif-echo"; fits its increments. Throws PolicySpecError naming the bad part.
std::unique_ptr<TeamPolicy> MakeAifPolicy(const std::string& text, const EnvSpec& spec);
// The policy with given increments (for tests, and the fitting rounds).
std::unique_ptr<TeamPolicy> MakeAifPolicy(const std::string& name, const EnvSpec& spec, const AifParameters& parameters,
                                          const AifIncrements& increments);

}  // namespace marla

#endif  // MARLA_POLICIES_AIF_POLICY_H_
