// VecEnv: E independent episodes of one decentralized active hypothesis testing problem,
// stepped together. Agent slot s = e * K + k addresses agent k of environment e.
//
// Contract
// - Episodes are numbered 0, 1, 2, ... in the order slots ask for them. Every random number of
//   episode n (the anomaly, and agent k's observation noise, drawn in the order of its samples)
//   comes from streams derived from (seed, n, k) only, so episode n is the same whatever the
//   slot, the number of slots, or the other episodes (common random numbers across policies).
// - Step() advances every live environment one step: every active agent acts at once. Sampling
//   process i gives N(mu, sigma^2) if i is the anomaly, else N(0, sigma^2), and adds
//   (mu o - mu^2 / 2) / sigma^2 to that agent's log-likelihood of "i is the anomaly". A stopped
//   agent stays stopped. An agent that has taken `horizon` samples can only stop: a sample
//   action is then a stop, declared by the rule.
// - When the last agent of an environment stops, its episode is summarised into finished()
//   and the slot starts the next episode at once (or goes idle once max_episodes were started),
//   so after Step() the per-slot state refers to the new episode.
// - Team reward of a step, identical for every agent: -c per agent that sampled, and at the end
//   -(J(wrong) + horizon_penalty * agents stopped by the horizon).
// - Messages (LAST_ACTION, QUANTIZED_EVIDENCE): what agent j did at step n (sampled i, with the
//   bin of the value it saw under QUANTIZED_EVIDENCE / declared d) is its message of
//   round n, sent to every peer k over the link (k, j); after j stopped it resends its
//   declaration every round. Each link delivers its round-n message with probability
//   1 - channel_loss, channel_delay rounds late: k reads it after step n + channel_delay (before
//   acting at step n + 1 + channel_delay). Loss draws come from a stream of (seed, n, k, j) only,
//   one draw per link and round, never from the observation noise, so an episode's samples do
//   not depend on the channel. received_symbol(s, j) is what slot s got from peer j this round:
//   kNoMessage when nothing arrived (not yet, lost, or still late), never the last symbol again.
//   Everything an agent reads of its peers (observation, counts, peer evidence, the classical
//   rules) is what it received. With loss 0 and delay 0, k receives j's round n-1 message at
//   step n, every round.
// - symbols_after_sample (LEARNED_SYMBOLS): a round is two Steps. The first plays the actions
//   (a sampling action's symbol is ignored, a stop's is sent); an env whose episode then ended
//   is summarised and restarted as above. If an agent sampled, the second Step (symbol_phase())
//   takes the symbols of the agents that sampled, chosen from their observations after the
//   sample, and sends the round's messages; it pays no reward and ends no episode.
// - The posterior is kept as log-likelihoods plus weights exp(L - ref) with a per-agent
//   reference that is re-based when needed, so it stays finite and normalised for any number of
//   steps while a sample touches one entry.
// - Not thread-safe; one VecEnv per thread. No allocation after construction.
#ifndef MARLA_ENV_VEC_ENV_H_
#define MARLA_ENV_VEC_ENV_H_

#include <cstdint>
#include <span>
#include <vector>

#include "env/env_spec.h"
#include "env/pooled_code_view.h"
#include "env/rng.h"

namespace marla {

// Declarations array entry meaning "use the env's declaration rule".
inline constexpr int32_t kRuleDeclaration = -2;
// Message symbol meaning "nothing received yet".
inline constexpr int32_t kNoMessage = -1;

class VecEnv {
 public:
  // max_episodes < 0: unlimited (slots restart forever).
  VecEnv(const EnvSpec& spec, int num_envs, uint64_t seed, int64_t max_episodes = -1);

  // Starts episodes 0 .. E-1 afresh (as at construction).
  void Reset();
  // Trajectory collection: stop starting new episodes (slots go idle as their episodes end),
  // or let idle slots start episodes again, numbered on from where the env left off.
  void set_max_episodes(int64_t max_episodes) { max_episodes_ = max_episodes; }
  void FillIdleSlots();
  int64_t next_episode() const { return next_episode_; }
  // Continue numbering from `episode` (a resumed run); call before FillIdleSlots.
  void set_next_episode(int64_t episode) { next_episode_ = episode; }

  // actions[s] for every agent slot (ignored for inactive agents and idle envs).
  // declarations (optional, may be empty): for a stop action under ARGMAX_POSTERIOR or
  // NOT_MINE, the declaration the agent makes instead of the rule's (a process id, or kNotMine
  // under NOT_MINE), kRuleDeclaration for the rule. Policies that keep their own beliefs
  // (fusion, pooled) declare the argmax of those beliefs this way.
  // An illegal action or declaration throws std::invalid_argument (a bug in the policy) and
  // leaves the env unchanged.
  void Step(std::span<const int32_t> actions, std::span<const int32_t> declarations = {});

  const EnvSpec& spec() const { return spec_; }
  // The peer-evidence increments this env observes through (has_peer_evidence), else null.
  const PeerEvidenceModel* peer_evidence_model() const { return evidence_increments_; }
  int num_envs() const { return num_envs_; }
  int num_agents() const { return k_; }
  int num_processes() const { return m_; }

  // Per environment.
  bool live(int e) const { return live_[e] != 0; }
  int64_t episode_index(int e) const { return episode_[e]; }
  int steps(int e) const { return steps_[e]; }
  int anomaly(int e) const { return anomaly_[e]; }  // ground truth: for tests and renders only
  bool any_live() const { return live_count_ > 0; }
  // Last Step(): team reward of env e, and whether its episode ended (and was replaced).
  double reward(int e) const { return reward_[e]; }
  bool done(int e) const { return done_[e] != 0; }

  // symbols_after_sample only: whether the env is in the second phase of a round, waiting for
  // the symbols of the agents that sampled in the first (the round's messages are sent then).
  // In it those agents are the active ones, their legal actions are every symbol with base
  // action 0, and Step takes those actions' symbols. Without the option always false.
  bool symbol_phase() const { return symbol_phase_; }

  // Per agent slot s = e * K + k. Active: acts in this Step (see symbol_phase).
  bool active(int s) const { return (symbol_phase_ ? chooses_symbol_[s] : active_[s]) != 0; }
  int samples(int s) const { return samples_[s]; }
  bool can_sample_more(int s) const { return samples_[s] < spec_.horizon; }
  // Unnormalised posterior weights w_i = exp(L_i - ref); posterior = w_i / weight_sum.
  const double* weights(int s) const { return &weight_[static_cast<size_t>(s) * m_]; }
  double weight_sum(int s) const { return weight_sum_[s]; }
  double posterior(int s, int i) const { return weights(s)[i] / weight_sum_[s]; }
  // Log-likelihoods including the log prior (log posterior up to a constant).
  const double* log_likelihood(int s) const { return &loglik_[static_cast<size_t>(s) * m_]; }
  // Process sampled and value observed in the last step (-1 / 0 if it did not sample).
  int last_sampled(int s) const { return last_sampled_[s]; }
  double last_observation(int s) const { return last_obs_[s]; }
  // What agent slot s broadcast last: kNoMessage, or a symbol of the spec's alphabet (sampled i,
  // with its sample's bin under QUANTIZED_EVIDENCE; declared d; declared "not mine";
  // env/env_spec.h). What a peer got of it is received_symbol.
  int32_t message_symbol(int s) const { return message_[s]; }
  // What agent slot s = e * K + k received from peer j (0 <= j < K, j != k) this round, in
  // message_symbol's alphabet; kNoMessage when nothing arrived on that link this round.
  int32_t received_symbol(int s, int j) const { return received_[static_cast<size_t>(s) * k_ + j]; }

  // Deployed agent (field/agent.h): a VecEnv of one environment can hold one agent of a team
  // whose other members are other processes. Nothing here acts for the peers (their slots stay
  // inactive), the field supplies the samples, and the network is the channel: the spec's loss
  // and delay are not applied, and the anomaly is not drawn (anomaly() is -1).
  // - BeginAgentEpisode starts episode `episode` for agent `agent` alone.
  // - ResolveAgentAction says what an action means now (a sample of `process`, or a stop with
  //   `declaration`: a sample action past the horizon is a stop by the rule, as in Step) and the
  //   symbol the agent broadcasts for it this round; it throws std::invalid_argument for an
  //   illegal action or declaration, as Step does. A sample's symbol under QUANTIZED_EVIDENCE
  //   depends on the value observed: it is kNoMessage here, and message_symbol(agent()) after
  //   PlayAgentAction.
  // - PlayAgentAction plays it, with the observation the field returned for a sample.
  // - ReceiveFromPeers hands the agent what arrived from each peer this round (K entries,
  //   kNoMessage for nothing; its own entry is ignored) before it acts again.
  struct AgentAction {
    bool sample;
    int32_t process_or_declaration;
    int32_t symbol;
  };
  void BeginAgentEpisode(int agent, int64_t episode);
  AgentAction ResolveAgentAction(int32_t action, int32_t declaration) const;
  void PlayAgentAction(const AgentAction& action, double observation);
  // symbols_after_sample: after a sample, the agent's env is in its symbol phase; this takes the
  // action the policy chose there (validated as Step does), leaves the phase and returns the
  // symbol to send this round.
  int32_t ChooseAgentSymbol(int32_t joint_action);
  void ReceiveFromPeers(std::span<const int32_t> symbols);
  int agent() const { return agent_; }

  // Writes E*K observations of observation_size() floats: the normalised posterior, then for
  // each peer j != k in order, one-hot of what was received from it this round (sampled or
  // declared) plus a "stopped" flag, all zero when nothing was received, then
  // (peer_sample_counts) ln(1 + n_ji) / ln(1 + horizon) for the n_ji messages "j sampled i"
  // received so far; then (has_peer_evidence) for each process the peers' evidence about it
  // read from the sampling messages received so far (ReadPeerSample with the spec's
  // peer_evidence_model), in nats / 10, clipped to [-5, 5]; a round with nothing received
  // from j reads nothing, and j's next sample that arrives is read against its last one that did.
  // With an echo-aware model each event is read with the increments of its echo bin: the bin of
  // what j had read of that process from this agent's own samples (replayed with stay/leave,
  // every message assumed delivered) up to the round before j chose. Under QUANTIZED_EVIDENCE
  // the last M values are instead the sum of the log-likelihood ratios of the bins received
  // about each process (EnvSpec::evidence_bin_llr), in nats / 10, clipped to [-5, 5]. Under
  // LEARNED_SYMBOLS each peer's slots are the one-hot of the symbol received this round, then
  // (peer_sample_counts) min(n_jt, 50) / 10 for the n_jt symbols t received from j so far.
  // Last (own_last_sample), 2M values: 1 at the process the agent sampled last, then at that
  // process its sample's log-likelihood ratio mu (x - mu / 2) / sigma^2, clipped to [-5, 5].
  void WriteObservations(std::span<float> out) const;
  void WriteObservation(int s, float* out) const;
  // Writes E global states of global_state_size() floats: each agent's observation, zeros for
  // agents that are no longer active.
  void WriteGlobalStates(std::span<float> out) const;
  // Legal action mask, num_actions() bytes per agent slot (all slots, or one).
  void WriteLegalActions(std::span<uint8_t> out) const;
  void WriteLegalActions(int s, uint8_t* out) const;

  // Episodes finished during the last Step().
  struct Finished {
    int64_t episode;
    int anomaly;
    int wrong;            // agents whose declaration was wrong
    int horizon_stopped;  // agents stopped with `horizon` samples
    int total_samples;
    double terminal_cost;  // J(wrong) + horizon penalties
    double bayes_risk;     // c * total_samples + terminal_cost
  };
  int finished_count() const { return finished_count_; }
  const Finished& finished(int f) const { return finished_[f]; }
  // Agent k of finished episode f: samples, declaration, and its own posterior of what it
  // declared (for NOT_MINE's "not mine", the posterior mass outside its access set).
  int finished_samples(int f, int k) const { return fin_samples_[f * k_ + k]; }
  int32_t finished_declaration(int f, int k) const { return fin_decl_[f * k_ + k]; }
  double finished_confidence(int f, int k) const { return fin_conf_[f * k_ + k]; }

  // The declaration the rule makes from agent slot s's own posterior.
  int32_t RuleDeclaration(int s) const;
  // Agent slot s's posterior probability of declaration d.
  double DeclarationProbability(int s, int32_t d) const;

 private:
  void Validate(std::span<const int32_t> actions, std::span<const int32_t> declarations) const;
  // Validate for one active slot s; `declaration` null when none was given.
  void ValidateSlot(int s, int32_t action, const int32_t* declaration) const;
  void ValidateSymbolAction(int s, int32_t action) const;
  // symbols_after_sample: the two phases of a round.
  void StepActions(std::span<const int32_t> actions, std::span<const int32_t> declarations);
  void StepSymbols(std::span<const int32_t> actions);
  void StartEpisode(int e);
  void Sample(int s, int process, double observation);
  void Stop(int s, int32_t declaration);
  void FinishEpisode(int e);
  void Rebase(int s);

  EnvSpec spec_;
  int num_envs_, k_, m_;
  uint64_t seed_;
  int64_t max_episodes_;
  int64_t next_episode_ = 0;
  int agent_ = -1;  // the deployed agent this env holds, -1 for a whole team
  int live_count_ = 0;
  double llr_scale_, llr_offset_;  // delta = llr_scale * o - llr_offset
  std::vector<double> log_prior_;
  std::vector<double> prior_cdf_;

  // Per environment.
  std::vector<uint8_t> live_, done_;
  std::vector<int64_t> episode_;
  std::vector<int> steps_, anomaly_, active_count_;
  std::vector<double> reward_;
  // Per agent slot.
  std::vector<uint8_t> active_;
  // symbols_after_sample: the phase, and per slot whether it sampled in this round's first phase.
  bool symbol_phase_ = false;
  std::vector<uint8_t> chooses_symbol_;
  std::vector<int> samples_, last_sampled_;
  // Per link (receiver slot s, peer j), index s * K + j: what arrived this round, the loss
  // stream (lossy channels only), and the messages on their way, channel_delay per link
  // (kNoMessage for a lost one), the one sent at step n at [link * delay + n % delay].
  std::vector<int32_t> received_, in_flight_;
  std::vector<Rng> link_rng_;
  void Transmit(int e);
  void Arrive(size_t link, int32_t symbol);
  // [(s * K + j) * W + i], W = count_width_per_peer(): messages "j sampled i" (LAST_ACTION) or
  // symbols i (LEARNED_SYMBOLS) slot s received, up to `horizon` (peer_sample_counts only).
  std::vector<int> received_count_;
  std::vector<float> count_feature_;  // the feature of n = 0 .. horizon (observation_width_per_peer)
  // observes_peer_evidence only: [s * M + i] what slot s read from its peers' messages about i
  // (nats); has_peer_evidence only: [s * K + j] peer j's last sampled process and its run, as
  // slot s received them.
  const PeerEvidenceModel* evidence_increments_ = nullptr;
  std::vector<double> evidence_;
  std::vector<int> peer_previous_, peer_run_;
  // Echo-aware models only, per slot: what its peers have read of each process from its own
  // sampling messages ([s * M + i]), its own last process and run as they read them, and this
  // round's sample not yet folded in (-1: none).
  std::vector<double> mirror_;
  std::vector<int> own_previous_, own_run_, own_pending_;
  void MirrorOwnSample(int s);
  void ReadPeerSamples(int e);
  // has_pooled_code_view only, per slot: its common view, and whether its own symbol of this
  // round is still to be added.
  PooledCodeViews pooled_view_;
  std::vector<uint8_t> view_own_pending_;
  void StartPooledView(int s);
  void ReadPooledView(int e);
  void ReadPeerBins(int e);
  std::vector<int32_t> declaration_, message_;
  std::vector<double> last_obs_, confidence_, ref_, weight_sum_;
  std::vector<double> loglik_, weight_;  // [s * M + i]
  std::vector<Rng> noise_rng_;
  // Finished episodes of the last step.
  int finished_count_ = 0;
  std::vector<Finished> finished_;
  std::vector<int> fin_samples_;
  std::vector<int32_t> fin_decl_;
  std::vector<double> fin_conf_;
};

// Calls f(e) for each live env e (one whose episode is still running), in order.
template <typename F>
void ForEachLiveEnv(const VecEnv& env, F&& f) {
  for (int e = 0; e < env.num_envs(); ++e) {
    if (env.live(e)) f(e);
  }
}

// Calls f(s, e, k) for each active agent slot s = e * K + k (agent k of live env e, not yet
// stopped), in slot order: the agents a policy acts for in this step.
template <typename F>
void ForEachActiveSlot(const VecEnv& env, F&& f) {
  const int k_agents = env.num_agents();
  ForEachLiveEnv(env, [&](int e) {
    for (int k = 0; k < k_agents; ++k) {
      const int s = e * k_agents + k;
      if (env.active(s)) f(s, e, k);
    }
  });
}

}  // namespace marla

#endif  // MARLA_ENV_VEC_ENV_H_
