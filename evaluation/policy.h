// TeamPolicy: chooses the actions of every active agent of every environment of a VecEnv.
//
// A decentralized policy computes agent k's action only from agent k's own posterior, its
// sample count and the messages it received (VecEnv::received_symbol from each peer; on a lossy
// channel some rounds bring nothing, which it must treat as unknown). The
// `pooled` reference is the one centralized policy here, and says so.
//
// Classical policies (policies/classical_policies.h, MakeClassicalPolicy):
//   threshold:P  sample the accessible process with the largest posterior; stop when the
//                largest posterior of a declarable hypothesis reaches P; declare it.
//   random:P     sample an accessible process uniformly; same stopping and declaration.
//   fusion:P     threshold:P on a belief that also folds in each peer's declaration when it
//                arrives, by Bayes' rule with the peer's confusion probabilities
//                P(declares d | h) = P if d is h's declaration, (1 - P) / (|D| - 1) otherwise;
//                under QUANTIZED_EVIDENCE also each received sample's bin, by its exact
//                log-likelihood ratio (EnvSpec::evidence_bin_llr).
//   fusion-code:P  fusion:P under LEARNED_SYMBOLS with at least 3M + 1 symbols (+1 under
//                NOT_MINE), over a fixed code of Q bits a sample, Q the most (up to 4) whose
//                (2^Q + 1) M + 1 symbols the alphabet holds (1 at 5 bits and M = 10, 4 at 8): a
//                sampling agent sends b M + i for its last sample, of process i, in bin b
//                (QUANTIZED_EVIDENCE's bins of Q bits), or the last symbol before its first; a
//                stopping one 2^Q M + d for declaration d (d = M for "not mine"). It folds in
//                each report by its bin's exact ratio and a declaration as fusion does:
//                QUANTIZED_EVIDENCE's Q bits sent one round later, the rule a learned code at
//                that budget has to beat, and a teacher for it. Under symbols_after_sample it
//                reports each sample in its own round, in the symbol phase.
//   fusion-code-compact:P  fusion-code under symbols_after_sample with two stop symbols instead
//                of M + 1: L M + 2 symbols, L = (symbols - 2) / M levels of each sample (up to
//                16; bins of equal mass under N(mu / 2, sigma^2)): b M + i for a sample of
//                process i in level b; L M "I declare the process I reported last", L M + 1
//                "I declare another" (heard as no declaration). At 5 bits and M = 10, 3 levels
//                where fusion-code has 2. A peer folds the first as fusion folds a declaration
//                when it heard that report, and nothing else.
//   aif:P        fusion:P plus what the peers' sampling actions reveal of their beliefs
//                (policies/aif_policy.h; "aif:P:LAMBDA:KAPPA" sets its two other constants);
//                under QUANTIZED_EVIDENCE the bins exactly as fusion, and the actions as well.
//   pooled:P     all agents pool their raw observations in one shared posterior; each samples
//                its accessible process with the largest shared posterior; all stop together
//                when the shared maximum reaches P (the full-information reference).
//   pooled-code:P  pooled:P under LEARNED_SYMBOLS with symbols_after_sample, decentralized:
//                each agent sends only the level of its sample (min(2^B, 64) levels) and acts
//                on a common view built from every level sent, which tells it which process
//                each peer sampled (policies/pooled_code_policy.h; meant for a channel without
//                loss or delay).
// "Declarable" hypotheses: the M processes, or under NOT_MINE the agent's own processes and
// "not mine" (whose probability is the posterior mass outside its access set).
#ifndef MARLA_EVALUATION_POLICY_H_
#define MARLA_EVALUATION_POLICY_H_

#include <cstdint>
#include <memory>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "env/env_spec.h"
#include "env/rng.h"
#include "env/vec_env.h"

namespace marla {

class TeamPolicy {
 public:
  virtual ~TeamPolicy() = default;
  // The spec string it was made from, e.g. "threshold:0.99".
  virtual std::string name() const = 0;
  // Fills actions[s] and declarations[s] for every agent slot (entries of inactive agents and
  // idle envs are ignored by the env). declarations[s] = kRuleDeclaration defers to the rule.
  virtual void Act(const VecEnv& env, std::span<int32_t> actions, std::span<int32_t> declarations) = 0;
  virtual bool decentralized() const { return true; }
  // The peer-evidence increments this policy's observations must be computed with (a
  // checkpoint's, as its actor was trained), or null: the scenario's own fit.
  virtual std::shared_ptr<const PeerEvidenceModel> observation_model() const { return nullptr; }
};

// The scenario as `policy` observes it: `spec` with the policy's observation model attached. An
// env made for the policy to act in is made from this. A policy without one observes no
// peer-evidence feature (the classical rules read the messages themselves), so where `spec`
// carries no model either, the env is made without that feature: its play is the same.
inline EnvSpec SpecObservedBy(const EnvSpec& spec, const TeamPolicy& policy) {
  EnvSpec observed = spec;
  if (auto model = policy.observation_model()) {
    observed.peer_evidence_model = std::move(model);
  } else if (!observed.peer_evidence_model) {
    observed.peer_evidence = false;
  }
  return observed;
}

// The second phase of a round under symbols_after_sample (VecEnv::symbol_phase): a rule that
// chooses no symbols sends symbol 0 (action 0) for each agent that sampled, and reads nothing,
// as the round's messages are not sent yet. Returns whether it did, so Act returns at once.
inline bool SendSymbolZero(const VecEnv& env, std::span<int32_t> actions) {
  if (!env.symbol_phase()) return false;
  ForEachActiveSlot(env, [&](int s, int, int) { actions[s] = 0; });
  return true;
}

// Per-agent random streams that restart with every episode, derived from (seed, episode index,
// agent, stream), so a stochastic policy gives episode n the same draws in any slot and any
// batch size (common random numbers). Call Sync before using at() in an Act.
class EpisodeStreams {
 public:
  EpisodeStreams(uint64_t seed, uint64_t stream) : seed_(seed), stream_(stream) {}
  void Sync(const VecEnv& env);
  Rng& at(int slot) { return rng_[slot]; }

 private:
  uint64_t seed_, stream_;
  std::vector<Rng> rng_;
  std::vector<int64_t> episode_;
};

class PolicySpecError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace marla

#endif  // MARLA_EVALUATION_POLICY_H_
