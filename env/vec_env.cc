#include "env/vec_env.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "env/episode_draws.h"

namespace marla {
namespace {

// Re-base a posterior when its weights leave [e^-kRebaseLog, e^kRebaseLog]: far from overflow
// and underflow of double, and rare (it costs M exps).
constexpr double kRebaseLog = 200.0;
const double kRebaseHigh = std::exp(kRebaseLog);
const double kRebaseLow = std::exp(-kRebaseLog);
constexpr uint64_t kChannelStream = 0xC4A7;  // above any agent id, so never an agent's noise stream

}  // namespace

VecEnv::VecEnv(const EnvSpec& spec, int num_envs, uint64_t seed, int64_t max_episodes)
    : spec_(spec),
      num_envs_(num_envs),
      k_(spec.num_agents),
      m_(spec.num_processes),
      seed_(seed),
      max_episodes_(max_episodes) {
  if (num_envs < 1) throw std::invalid_argument("VecEnv: num_envs must be >= 1, got " + std::to_string(num_envs));
  const double var = spec.noise_std * spec.noise_std;
  llr_scale_ = spec.anomaly_mean / var;
  llr_offset_ = spec.anomaly_mean * spec.anomaly_mean / (2.0 * var);
  for (double p : spec.prior) log_prior_.push_back(std::log(p));
  prior_cdf_ = PriorCdf(spec);

  const size_t e = num_envs, s = static_cast<size_t>(num_envs) * k_;
  live_.assign(e, 0);
  done_.assign(e, 0);
  episode_.assign(e, -1);
  steps_.assign(e, 0);
  anomaly_.assign(e, 0);
  active_count_.assign(e, 0);
  reward_.assign(e, 0.0);
  active_.assign(s, 0);
  chooses_symbol_.assign(s, 0);
  samples_.assign(s, 0);
  last_sampled_.assign(s, -1);
  declaration_.assign(s, kRuleDeclaration);
  message_.assign(s, kNoMessage);
  last_obs_.assign(s, 0.0);
  confidence_.assign(s, 0.0);
  ref_.assign(s, 0.0);
  weight_sum_.assign(s, 1.0);
  loglik_.assign(s * m_, 0.0);
  weight_.assign(s * m_, 0.0);
  const size_t links = s * k_;
  received_.assign(links, kNoMessage);
  in_flight_.assign(links * spec.channel_delay, kNoMessage);
  if (spec.channel_loss > 0.0) link_rng_.assign(links, Rng());
  if (spec.peer_sample_counts) {
    received_count_.assign(links * spec.count_width_per_peer(), 0);  // saturating at `horizon`
    for (int n = 0; n <= spec.horizon; ++n) {
      count_feature_.push_back(static_cast<float>(
          spec.messages == LEARNED_SYMBOLS ? std::min(n, 50) / 10.0 : std::log1p(n) / std::log1p(spec.horizon)));
    }
  }
  if (spec.has_peer_evidence() || spec.has_quantized_evidence()) evidence_.assign(s * m_, 0.0);
  if (spec.has_pooled_code_view()) {
    pooled_view_ = PooledCodeViews(spec, static_cast<int>(s));
    view_own_pending_.assign(s, 0);
  }
  if (spec.has_peer_evidence()) {
    if (!spec.peer_evidence_model) {
      throw std::invalid_argument("VecEnv: env.peer_evidence is on for " + spec.Describe() +
                                  " but the spec carries no peer-evidence increments (attach the scenario's with "
                                  "WithObservationModel, or a policy's with SpecObservedBy)");
    }
    evidence_increments_ = spec.peer_evidence_model.get();
    peer_previous_.assign(s * k_, -1);
    peer_run_.assign(s * k_, 0);
    if (evidence_increments_->echo()) {
      const auto& model = *evidence_increments_;
      if (model.echo_stay.size() != kPeerEvidenceEchoTable || model.echo_leave.size() != kPeerEvidenceEchoTable) {
        throw std::invalid_argument("VecEnv: the peer-evidence model's echo tables need " +
                                    std::to_string(kPeerEvidenceEchoTable) + " values each, got " +
                                    std::to_string(model.echo_stay.size()) + " and " +
                                    std::to_string(model.echo_leave.size()));
      }
      mirror_.assign(s * m_, 0.0);
      own_previous_.assign(s, -1);
      own_run_.assign(s, 0);
      own_pending_.assign(s, -1);
    }
  }
  noise_rng_.assign(s, Rng());
  finished_.assign(e, Finished{});
  fin_samples_.assign(s, 0);
  fin_decl_.assign(s, 0);
  fin_conf_.assign(s, 0.0);
  Reset();
}

void VecEnv::Reset() {
  next_episode_ = 0;
  live_count_ = 0;
  finished_count_ = 0;
  symbol_phase_ = false;
  std::fill(chooses_symbol_.begin(), chooses_symbol_.end(), 0);
  std::fill(live_.begin(), live_.end(), 0);
  for (int e = 0; e < num_envs_; ++e) StartEpisode(e);
}

void VecEnv::FillIdleSlots() {
  for (int e = 0; e < num_envs_; ++e) {
    if (!live_[e]) StartEpisode(e);
  }
}

void VecEnv::StartEpisode(int e) {
  if (live_[e]) --live_count_;
  live_[e] = 0;
  steps_[e] = 0;
  active_count_[e] = 0;
  for (int k = 0; k < k_; ++k) active_[e * k_ + k] = 0;
  if (max_episodes_ >= 0 && next_episode_ >= max_episodes_) {
    episode_[e] = -1;
    return;
  }
  const int64_t n = next_episode_++;
  episode_[e] = n;
  live_[e] = 1;
  ++live_count_;
  anomaly_[e] = DrawAnomaly(prior_cdf_, seed_, n);
  active_count_[e] = k_;
  for (int k = 0; k < k_; ++k) {
    const int s = e * k_ + k;
    active_[s] = 1;
    samples_[s] = 0;
    last_sampled_[s] = -1;
    last_obs_[s] = 0.0;
    declaration_[s] = kRuleDeclaration;
    message_[s] = kNoMessage;
    confidence_[s] = 0.0;
    const size_t links = static_cast<size_t>(s) * k_;
    std::fill_n(received_.begin() + links, k_, kNoMessage);
    const int delay = spec_.channel_delay;
    std::fill_n(in_flight_.begin() + links * delay, static_cast<size_t>(k_) * delay, kNoMessage);
    if (!link_rng_.empty()) {
      for (int j = 0; j < k_; ++j) {
        link_rng_[links + j].Seed(
            DeriveSeed(seed_, static_cast<uint64_t>(n), kChannelStream, static_cast<uint64_t>(k) * k_ + j));
      }
    }
    if (spec_.peer_sample_counts) {
      const size_t width = spec_.count_width_per_peer();
      std::fill_n(received_count_.begin() + links * width, k_ * width, 0);
    }
    if (!evidence_.empty()) std::fill_n(evidence_.begin() + static_cast<size_t>(s) * m_, m_, 0.0);
    if (!pooled_view_.empty()) StartPooledView(s);
    if (evidence_increments_) {
      std::fill_n(peer_previous_.begin() + static_cast<size_t>(s) * k_, k_, -1);
      std::fill_n(peer_run_.begin() + static_cast<size_t>(s) * k_, k_, 0);
    }
    if (!mirror_.empty()) {
      std::fill_n(mirror_.begin() + static_cast<size_t>(s) * m_, m_, 0.0);
      own_previous_[s] = -1;
      own_run_[s] = 0;
      own_pending_[s] = -1;
    }
    noise_rng_[s] = NoiseStream(seed_, n, k);
    std::copy(log_prior_.begin(), log_prior_.end(), loglik_.begin() + static_cast<size_t>(s) * m_);
    Rebase(s);
  }
}

void VecEnv::Rebase(int s) {
  const double* l = &loglik_[static_cast<size_t>(s) * m_];
  double* w = &weight_[static_cast<size_t>(s) * m_];
  const double ref = *std::max_element(l, l + m_);
  double sum = 0.0;
  for (int i = 0; i < m_; ++i) {
    w[i] = std::exp(l[i] - ref);
    sum += w[i];
  }
  ref_[s] = ref;
  weight_sum_[s] = sum;
}

void VecEnv::Sample(int s, int process, double o) {
  const size_t base = static_cast<size_t>(s) * m_;
  loglik_[base + process] += llr_scale_ * o - llr_offset_;
  const double w = std::exp(loglik_[base + process] - ref_[s]);
  weight_[base + process] = w;
  double sum = 0.0, top = 0.0;
  const double* ws = &weight_[base];
  for (int i = 0; i < m_; ++i) {
    sum += ws[i];
    top = std::max(top, ws[i]);
  }
  weight_sum_[s] = sum;
  if (top > kRebaseHigh || top < kRebaseLow) Rebase(s);
  ++samples_[s];
  last_sampled_[s] = process;
  last_obs_[s] = o;
  if (spec_.messages != LEARNED_SYMBOLS) message_[s] = spec_.SampleSymbol(process, spec_.EvidenceBin(o));
}

int32_t VecEnv::RuleDeclaration(int s) const {
  return SummarizeBelief(spec_, s % k_, weights(s), weight_sum_[s]).declaration;
}

double VecEnv::DeclarationProbability(int s, int32_t d) const {
  const double* w = weights(s);
  if (d != kNotMine) return w[d] / weight_sum_[s];
  const int k = s % k_;
  double outside = 0.0;
  for (int i = 0; i < m_; ++i) {
    if (!spec_.can_sample(k, i)) outside += w[i];
  }
  return outside / weight_sum_[s];
}

void VecEnv::Stop(int s, int32_t declaration) {
  const int e = s / k_;
  active_[s] = 0;
  --active_count_[e];
  declaration_[s] = declaration;
  confidence_[s] = DeclarationProbability(s, declaration);
  last_sampled_[s] = -1;
  if (spec_.messages != LEARNED_SYMBOLS) message_[s] = spec_.DeclarationSymbol(declaration);
}

void VecEnv::FinishEpisode(int e) {
  Finished& f = finished_[finished_count_];
  f.episode = episode_[e];
  f.anomaly = anomaly_[e];
  int* samples = &fin_samples_[static_cast<size_t>(finished_count_) * k_];
  int32_t* declarations = &fin_decl_[static_cast<size_t>(finished_count_) * k_];
  for (int k = 0; k < k_; ++k) {
    const int s = e * k_ + k;
    samples[k] = samples_[s];
    declarations[k] = declaration_[s];
    fin_conf_[finished_count_ * k_ + k] = confidence_[s];
  }
  const EpisodeScore score =
      ScoreEpisode(spec_, anomaly_[e], std::span<const int>(samples, k_), std::span<const int32_t>(declarations, k_));
  f.wrong = score.wrong;
  f.horizon_stopped = score.horizon_stopped;
  f.total_samples = score.total_samples;
  f.terminal_cost = score.terminal_cost;
  f.bayes_risk = score.bayes_risk;
  reward_[e] -= f.terminal_cost;
  done_[e] = 1;
  ++finished_count_;
}

void VecEnv::Step(std::span<const int32_t> actions, std::span<const int32_t> declarations) {
  const size_t slots = static_cast<size_t>(num_envs_) * k_;
  if (actions.size() != slots) {
    throw std::invalid_argument("VecEnv::Step: expected " + std::to_string(slots) + " actions, got " +
                                std::to_string(actions.size()));
  }
  if (!declarations.empty() && declarations.size() != slots) {
    throw std::invalid_argument("VecEnv::Step: expected " + std::to_string(slots) + " declarations, got " +
                                std::to_string(declarations.size()));
  }
  if (symbol_phase_) {
    StepSymbols(actions);
    return;
  }
  Validate(actions, declarations);
  StepActions(actions, declarations);
}

void VecEnv::StepActions(std::span<const int32_t> actions, std::span<const int32_t> declarations) {
  finished_count_ = 0;
  const bool learned = spec_.declaration == LEARNED;
  const bool after_sample = spec_.symbols_after_sample;
  const bool learned_symbols = spec_.messages == LEARNED_SYMBOLS;
  for (int e = 0; e < num_envs_; ++e) {
    done_[e] = 0;
    reward_[e] = 0.0;
    if (!live_[e]) continue;
    ++steps_[e];
    int sampled = 0;
    for (int k = 0; k < k_; ++k) {
      const int s = e * k_ + k;
      if (!active_[s]) continue;  // it resends its last message
      const int32_t a = spec_.BaseAction(actions[s]);
      if (learned_symbols) message_[s] = spec_.ActionSymbol(actions[s]);  // a sampler's: replaced in its phase
      if (a < m_) {
        if (samples_[s] < spec_.horizon) {
          Sample(s, a, DrawObservation(spec_, a == anomaly_[e], noise_rng_[s]));
          if (!mirror_.empty()) own_pending_[s] = a;
          if (after_sample) chooses_symbol_[s] = 1;
          ++sampled;
        } else {
          Stop(s, RuleDeclaration(s));
        }
        continue;
      }
      int32_t d = learned ? a - m_ : (declarations.empty() ? kRuleDeclaration : declarations[s]);
      if (d == kRuleDeclaration) d = RuleDeclaration(s);
      Stop(s, d);
    }
    reward_[e] = -spec_.sampling_cost * sampled;
    if (after_sample) {
      // The messages wait for the symbol phase; an ended episode has nobody left to hear them.
      if (active_count_[e] == 0) {
        FinishEpisode(e);
        StartEpisode(e);
      } else {
        symbol_phase_ = true;
      }
      continue;
    }
    if (spec_.messages != NONE) Transmit(e);
    if (evidence_increments_) ReadPeerSamples(e);
    if (spec_.has_quantized_evidence()) ReadPeerBins(e);
    if (!mirror_.empty()) {
      for (int k = 0; k < k_; ++k) MirrorOwnSample(e * k_ + k);
    }
    if (active_count_[e] == 0) {
      FinishEpisode(e);
      StartEpisode(e);
    }
  }
}

void VecEnv::StepSymbols(std::span<const int32_t> actions) {
  for (int s = 0; s < num_envs_ * k_; ++s) {
    if (chooses_symbol_[s]) ValidateSymbolAction(s, actions[s]);
  }
  finished_count_ = 0;
  for (int e = 0; e < num_envs_; ++e) {
    done_[e] = 0;
    reward_[e] = 0.0;
    bool round_open = false;
    for (int k = 0; k < k_; ++k) {
      const int s = e * k_ + k;
      if (!chooses_symbol_[s]) continue;
      message_[s] = spec_.ActionSymbol(actions[s]);
      chooses_symbol_[s] = 0;
      if (!pooled_view_.empty()) view_own_pending_[s] = 1;
      round_open = true;
    }
    if (!round_open) continue;
    Transmit(e);
    if (!pooled_view_.empty()) ReadPooledView(e);
  }
  symbol_phase_ = false;
}

void VecEnv::ValidateSymbolAction(int s, int32_t action) const {
  if (!spec_.IsSymbolPhaseAction(action)) {
    throw std::invalid_argument("VecEnv::Step: action " + std::to_string(action) + " of agent " +
                                std::to_string(s % k_) + " in the symbol phase is not a symbol with base action 0");
  }
}

// Sends every agent's message of this round (message_, its action this step or its declaration)
// over each link of env e, and delivers what arrives this round into received_.
void VecEnv::Transmit(int e) {
  const int delay = spec_.channel_delay;
  const double loss = spec_.channel_loss;
  const int ring = delay > 0 ? steps_[e] % delay : 0;
  for (int k = 0; k < k_; ++k) {
    const size_t links = static_cast<size_t>(e * k_ + k) * k_;
    for (int j = 0; j < k_; ++j) {
      if (j == k) continue;
      const size_t link = links + j;
      int32_t sent = message_[e * k_ + j];
      // One draw per link and round whatever is sent, so round n's loss is the same draw for
      // every policy.
      if (loss > 0.0 && link_rng_[link].Uniform() < loss) sent = kNoMessage;
      int32_t arrived = sent;
      if (delay > 0) {
        int32_t& slot = in_flight_[link * delay + ring];  // holds the message sent `delay` steps ago
        arrived = slot;
        slot = sent;
      }
      Arrive(link, arrived);
    }
  }
}

void VecEnv::Arrive(size_t link, int32_t symbol) {
  received_[link] = symbol;
  // LAST_ACTION's symbols below M are "sampled i"; every learned symbol is counted. A peer that
  // has stopped resends its last symbol each round, so a count can pass the horizon: it stops there.
  if (!spec_.peer_sample_counts) return;
  const int width = spec_.count_width_per_peer();
  if (symbol < 0 || symbol >= width) return;
  int& count = received_count_[link * width + symbol];
  if (count < spec_.horizon) ++count;
}

// Each active agent of env e reads the sampling messages its peers' links delivered this round,
// as aif does: a round with nothing from a peer reads nothing, and the next sample that arrives
// is read against the last one that did. A declaration ends the peer's sampling.
void VecEnv::ReadPeerSamples(int e) {
  for (int k = 0; k < k_; ++k) {
    const int s = e * k_ + k;
    if (!active_[s]) continue;
    for (int j = 0; j < k_; ++j) {
      if (j == k) continue;
      const size_t tracker = static_cast<size_t>(s) * k_ + j;
      const int32_t symbol = received_[tracker];
      if (symbol == kNoMessage || symbol >= m_) continue;
      int judged = -1, run_index = 0;
      bool stay = false;
      double increment = ReadPeerSample(*evidence_increments_, symbol, peer_previous_[tracker], peer_run_[tracker],
                                        &judged, &stay, &run_index);
      if (judged < 0) continue;
      if (!mirror_.empty()) {
        // The peer chose `symbol` having read this agent's samples up to the one before this
        // round's (mirror_ holds those until MirrorOwnSample folds this round's in).
        increment =
            EchoIncrement(*evidence_increments_, mirror_[static_cast<size_t>(s) * m_ + judged], stay, run_index);
      }
      evidence_[static_cast<size_t>(s) * m_ + judged] += increment;
    }
  }
}

// Each active agent of env e adds the log-likelihood ratio of each sample's bin its peers' links
// delivered this round to its evidence about the process sampled.
void VecEnv::ReadPeerBins(int e) {
  for (int k = 0; k < k_; ++k) {
    const int s = e * k_ + k;
    if (!active_[s]) continue;
    for (int j = 0; j < k_; ++j) {
      if (j == k) continue;
      const int32_t symbol = received_[static_cast<size_t>(s) * k_ + j];
      const int process = spec_.SymbolProcess(symbol);
      if (process < 0) continue;
      evidence_[static_cast<size_t>(s) * m_ + process] += spec_.evidence_bin_llr[spec_.SymbolBin(symbol)];
    }
  }
}

// The view before any symbol: the prior.
void VecEnv::StartPooledView(int s) {
  pooled_view_.Start(s);
  view_own_pending_[s] = 0;
}

// Each active agent of env e adds this round's symbols to its view, each at the process its
// sender samples by the view: its own (if it sampled) too, even where it sampled another, so
// that its view stays the one its peers keep of it.
void VecEnv::ReadPooledView(int e) {
  for (int k = 0; k < k_; ++k) {
    const int s = e * k_ + k;
    if (!active_[s]) continue;
    for (int j = 0; j < k_; ++j) {
      int32_t symbol = received_[static_cast<size_t>(s) * k_ + j];
      if (j == k) {
        if (!view_own_pending_[s]) continue;
        view_own_pending_[s] = 0;
        symbol = message_[s];
      }
      pooled_view_.Add(s, j, symbol);
    }
    pooled_view_.Pick(s);
  }
}

// Folds slot s's sample of this round, if any, into what its peers have read from it, as they
// read it (the model's stay/leave, every message assumed to arrive).
void VecEnv::MirrorOwnSample(int s) {
  const int32_t process = own_pending_[s];
  if (process < 0) return;
  own_pending_[s] = -1;
  marla::MirrorOwnSample(*evidence_increments_, process, own_previous_[s], own_run_[s],
                         &mirror_[static_cast<size_t>(s) * m_]);
}

// All checks happen before anything changes, so a rejected step leaves the env as it was.
void VecEnv::Validate(std::span<const int32_t> actions, std::span<const int32_t> declarations) const {
  for (int e = 0; e < num_envs_; ++e) {
    if (!live_[e]) continue;
    for (int k = 0; k < k_; ++k) {
      const int s = e * k_ + k;
      if (active_[s]) ValidateSlot(s, actions[s], declarations.empty() ? nullptr : &declarations[s]);
    }
  }
}

void VecEnv::ValidateSlot(int s, int32_t action, const int32_t* declaration) const {
  const int k = s % k_;
  const int num_actions = spec_.num_actions();
  if (action < 0 || action >= num_actions) {
    throw std::invalid_argument("VecEnv::Step: action " + std::to_string(action) + " of agent " + std::to_string(k) +
                                " out of range 0.." + std::to_string(num_actions - 1));
  }
  const int32_t a = spec_.BaseAction(action);
  if (a < m_) {
    if (!spec_.can_sample(k, a)) {
      throw std::invalid_argument("VecEnv::Step: agent " + std::to_string(k) + " cannot sample process " +
                                  std::to_string(a));
    }
    return;
  }
  if (spec_.declaration == LEARNED || declaration == nullptr) return;
  const int32_t d = *declaration;
  if (d == kRuleDeclaration) return;
  const bool valid = d == kNotMine ? spec_.declaration == NOT_MINE
                                   : d >= 0 && d < m_ && (spec_.declaration != NOT_MINE || spec_.can_sample(k, d));
  if (!valid) {
    throw std::invalid_argument("VecEnv::Step: agent " + std::to_string(k) + " declared " + std::to_string(d) +
                                ", which " + DeclarationRule_Name(spec_.declaration) + " does not allow");
  }
}

}  // namespace marla
