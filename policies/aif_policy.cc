#include "policies/aif_policy.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <mutex>

#include "env/rng.h"
#include "env/scenario_identity.h"
#include "evaluation/eval_stats.h"
#include "policies/threshold_decision.h"
#include "process/stop_signal.h"

namespace marla {
namespace {

constexpr uint64_t kFitStream = 0xA1F5EED;

// Counts of stay/leave events by run length and by whether the run's process was the anomaly,
// for one context (all events, or those of one echo bin).
struct EventCounts {
  std::vector<double> stay_anomalous, leave_anomalous, stay_normal, leave_normal;
  EventCounts()
      : stay_anomalous(kAifMaxRun, 0),
        leave_anomalous(kAifMaxRun, 0),
        stay_normal(kAifMaxRun, 0),
        leave_normal(kAifMaxRun, 0) {}
};

// log P(stay | anomalous) - log P(stay | normal) per run length, and the same for a leave,
// shrunk by lambda (Laplace-smoothed).
void FitFromCounts(const EventCounts& counts, double lambda, std::vector<double>& stay, std::vector<double>& leave) {
  stay.assign(kAifMaxRun, 0.0);
  leave.assign(kAifMaxRun, 0.0);
  for (int r = 0; r < kAifMaxRun; ++r) {
    const double stay_a = (counts.stay_anomalous[r] + 1) / (counts.stay_anomalous[r] + counts.leave_anomalous[r] + 2);
    const double stay_n = (counts.stay_normal[r] + 1) / (counts.stay_normal[r] + counts.leave_normal[r] + 2);
    stay[r] = lambda * std::log(stay_a / stay_n);
    leave[r] = lambda * std::log((1 - stay_a) / (1 - stay_n));
  }
}

class AifPolicy : public TeamPolicy {
 public:
  AifPolicy(std::string name, const EnvSpec& spec, const AifParameters& parameters, AifIncrements increments)
      : name_(std::move(name)),
        parameters_(parameters),
        increments_(std::move(increments)),
        log_confusion_(DeclarationLogConfusion(spec, parameters.p)) {}

  std::string name() const override { return name_; }
  // Fitting: events are counted into counts[0] (all) and counts[1 + bin] (echo bins).
  void set_recorder(EventCounts* counts) { counts_ = counts; }

  void Act(const VecEnv& env, std::span<int32_t> actions, std::span<int32_t> declarations) override {
    if (SendSymbolZero(env, actions)) return;
    const int k_agents = env.num_agents(), m = env.num_processes();
    const size_t slots = static_cast<size_t>(env.num_envs()) * k_agents;
    if (evidence_.size() != slots * m) {
      evidence_.assign(slots * m, 0.0);
      previous_.assign(slots * k_agents, -1);
      run_.assign(slots * k_agents, 0);
      folded_.assign(slots * k_agents, 0);
      own_previous_.assign(slots, -1);
      own_run_.assign(slots, 0);
      own_pending_.assign(slots, -1);
      mirror_.assign(slots * m, 0.0);
      episode_.assign(env.num_envs(), -1);
      belief_.assign(m, 0.0);
    }
    const bool messages = env.spec().messages != NONE;
    ForEachLiveEnv(env, [&](int e) {
      if (episode_[e] == env.episode_index(e)) return;
      episode_[e] = env.episode_index(e);  // a new episode: forget the last one's evidence
      for (int k = 0; k < k_agents; ++k) {
        const size_t s = static_cast<size_t>(e) * k_agents + k;
        std::fill_n(&evidence_[s * m], m, 0.0);
        std::fill_n(&previous_[s * k_agents], k_agents, -1);
        std::fill_n(&run_[s * k_agents], k_agents, 0);
        std::fill_n(&folded_[s * k_agents], k_agents, 0);
        own_previous_[s] = -1;
        own_run_[s] = 0;
        own_pending_[s] = -1;
        std::fill_n(&mirror_[s * m], m, 0.0);
      }
    });
    ForEachActiveSlot(env, [&](int s, int e, int k) {
      if (messages) Read(env, e, k);
      if (messages && parameters_.echo) FoldOwnSample(s, env.num_processes());
      Decide(env, s, actions, declarations);
      if (messages && parameters_.echo) own_pending_[s] = actions[s] < env.num_processes() ? actions[s] : -1;
    });
  }

 private:
  // Folds what agent k of env e received this step into its peer evidence. While a peer is
  // active its message is new every round (what it did at one earlier step). Events (stay or
  // leave) are read between consecutive sampling messages that arrived: a round with nothing
  // received changes nothing, and the next sample that arrives is compared with the last one.
  void Read(const VecEnv& env, int e, int k) {
    const EnvSpec& spec = env.spec();
    const int k_agents = env.num_agents(), m = env.num_processes();
    const size_t s = static_cast<size_t>(e) * k_agents + k;
    double* evidence = &evidence_[s * m];
    for (int j = 0; j < k_agents; ++j) {
      if (j == k) continue;
      const int32_t symbol = env.received_symbol(static_cast<int>(s), j);
      const size_t sj = s * k_agents + j;
      if (symbol == kNoMessage) {
        continue;  // lost or late: the event is read at the next sample that arrives
      } else if (const int process = spec.SymbolProcess(symbol); process >= 0) {
        // QUANTIZED_EVIDENCE: the sample's bin is read exactly, the action as under LAST_ACTION.
        if (spec.messages == QUANTIZED_EVIDENCE) evidence[process] += spec.evidence_bin_llr[spec.SymbolBin(symbol)];
        int judged = -1, r = 0;
        bool stay = false;
        double increment = ReadPeerSample(increments_, process, previous_[sj], run_[sj], &judged, &stay, &r);
        if (judged < 0) continue;
        // The peer chose `symbol` holding what it had read of `judged` from this agent's own
        // messages (mirror_: up to the step before it chose; this agent's last sample is folded
        // in after the read): the more that was, the more a stay or leave says about this
        // agent's samples rather than the peer's own.
        const double read = parameters_.echo ? mirror_[s * m + judged] : 0.0;
        const int bin = parameters_.echo ? PeerEvidenceEchoBin(read) : -1;
        if (bin >= 0) increment = EchoIncrement(increments_, read, stay, r);
        evidence[judged] += increment;
        if (counts_) {
          const bool anomalous = judged == env.anomaly(e);  // fitting only: its own episodes
          for (EventCounts* counts : {&counts_[0], bin >= 0 ? &counts_[1 + bin] : nullptr}) {
            if (!counts) continue;
            (stay ? (anomalous ? counts->stay_anomalous : counts->stay_normal)
                  : (anomalous ? counts->leave_anomalous : counts->leave_normal))[r] += 1;
          }
        }
      } else if (const int d = spec.SymbolDeclarationIndex(symbol); d >= 0 && !folded_[sj]) {
        const double* lc = &log_confusion_[(static_cast<size_t>(j) * (m + 1) + d) * m];
        for (int h = 0; h < m; ++h) evidence[h] += lc[h];
        folded_[sj] = 1;
      }
    }
  }

  // Folds this slot's sample of the last step, which its peers read this round, into mirror_.
  void FoldOwnSample(int s, int m) {
    if (own_pending_[s] < 0) return;
    MirrorOwnSample(increments_, own_pending_[s], own_previous_[s], own_run_[s], &mirror_[static_cast<size_t>(s) * m]);
    own_pending_[s] = -1;
  }

  void Decide(const VecEnv& env, int s, std::span<int32_t> actions, std::span<int32_t> declarations) {
    const int m = env.num_processes(), k = s % env.num_agents();
    const double* l = env.log_likelihood(s);
    const double* evidence = &evidence_[static_cast<size_t>(s) * m];
    double top = -INFINITY;
    for (int i = 0; i < m; ++i) top = std::max(top, l[i] + evidence[i]);
    double sum = 0.0;
    for (int i = 0; i < m; ++i) sum += belief_[i] = std::exp(l[i] + evidence[i] - top);
    const BeliefSummary b = SummarizeBelief(env.spec(), k, belief_.data(), sum);
    int target = -1;
    double best = -INFINITY;
    for (int i = 0; i < m; ++i) {
      const double score = l[i] + parameters_.kappa * evidence[i];
      if (env.spec().can_sample(k, i) && score > best) best = score, target = i;
    }
    DecideThreshold(env, s, b, parameters_.p, actions, declarations, target);
  }

  std::string name_;
  AifParameters parameters_;
  AifIncrements increments_;
  std::vector<double> log_confusion_;
  EventCounts* counts_ = nullptr;          // [1 + kAifEchoBins], fitting only
  std::vector<double> evidence_, belief_;  // evidence_: [slot * M + i], the peers' evidence
  std::vector<int> previous_, run_;        // [slot * K + j]: peer j's last process and its run
  // [slot]: its own last process and run, as peers read them, and its sample of the last step
  // not yet folded into mirror_ (-1: none).
  std::vector<int> own_previous_, own_run_, own_pending_;
  std::vector<double> mirror_;  // [slot * M + i]: what its peers have read of i from it
  std::vector<uint8_t> folded_;
  std::vector<int64_t> episode_;
};

double ParseNumber(const std::string& text, const std::string& part, const char* what, double lo, double hi,
                   bool open) {
  char* end = nullptr;
  const double v = std::strtod(part.c_str(), &end);
  const bool inside = open ? (v > lo && v < hi) : (v >= lo && v <= hi);
  if (part.empty() || end == part.c_str() || *end != '\0' || !std::isfinite(v) || !inside) {
    throw PolicySpecError("policy '" + text + "': " + what + " = '" + part + "' must be a number in " +
                          (open ? "(" : "[") + std::to_string(lo).substr(0, 3) + ", " +
                          std::to_string(hi).substr(0, 3) + (open ? ")" : "]"));
  }
  return v;
}

}  // namespace

double DefaultAifLambda(const EnvSpec& spec, bool echo) {
  if (spec.messages == QUANTIZED_EVIDENCE) return spec.num_agents <= 2 ? 0.3 : 0.15;
  if (spec.num_agents <= 2) return 0.7;
  return echo ? 0.45 : 0.35;
}

AifIncrements FitAifIncrements(const EnvSpec& spec_in, const AifParameters& parameters_in) {
  AifParameters parameters = parameters_in;
  if (parameters.lambda < 0) parameters.lambda = DefaultAifLambda(spec_in, parameters.echo);
  AifIncrements increments;
  increments.stay.assign(kAifMaxRun, 0.0);
  increments.leave.assign(kAifMaxRun, 0.0);
  if (parameters.echo) increments.echo_stay = increments.echo_leave = std::vector<double>(kAifEchoTable, 0.0);
  if (spec_in.messages == NONE || spec_in.num_agents < 2) return increments;  // nothing to read
  EnvSpec spec = spec_in;
  spec.peer_evidence = false;  // the rule needs no observation feature (and fitting needs none)
  for (int round = 0; round < kAifFitRounds; ++round) {
    AifPolicy policy("aif-fit", spec, parameters, increments);
    EventCounts counts[1 + kAifEchoBins];
    policy.set_recorder(counts);
    EvalOptions options;
    options.episodes = kAifFitEpisodes;
    options.seed = DeriveSeed(kFitStream, static_cast<uint64_t>(round));
    options.stop = &StopFlag();
    try {
      Evaluate(spec, policy, options);
    } catch (const Interrupted&) {
      throw Interrupted("stopped while fitting the aif increments for " + spec_in.Describe());
    }
    FitFromCounts(counts[0], parameters.lambda, increments.stay, increments.leave);
    if (parameters.echo) {
      for (int b = 0; b < kAifEchoBins; ++b) {
        std::vector<double> stay, leave;
        FitFromCounts(counts[1 + b], parameters.lambda, stay, leave);
        std::copy(stay.begin(), stay.end(), increments.echo_stay.begin() + b * kAifMaxRun);
        std::copy(leave.begin(), leave.end(), increments.echo_leave.begin() + b * kAifMaxRun);
      }
    }
  }
  return increments;
}

const AifIncrements& PeerEvidenceIncrements(const EnvSpec& spec) {
  static std::mutex mutex;
  static std::map<std::string, AifIncrements> cache;
  // Every field that changes play: Describe() reduces access sets to ranges and leaves out the
  // horizon penalty, so two scenarios could have shared one fit.
  const std::string key = ScenarioIdentity(spec);
  std::lock_guard<std::mutex> lock(mutex);
  auto it = cache.find(key);
  if (it == cache.end()) {
    // Seconds at small M and K, a minute at M = 100, K = 8 (docs/performance.md): say so.
    std::fprintf(stderr, "fitting the peer-evidence increments for %s (%d rounds of %d episodes)\n",
                 spec.Describe().c_str(), kAifFitRounds, kAifFitEpisodes);
    AifParameters parameters;
    parameters.p = 0.95;
    parameters.echo = spec.peer_evidence_echo;
    it = cache.emplace(key, FitAifIncrements(spec, parameters)).first;
  }
  return it->second;
}

std::unique_ptr<TeamPolicy> MakeAifPolicy(const std::string& name, const EnvSpec& spec, const AifParameters& parameters,
                                          const AifIncrements& increments) {
  const size_t echo_size = parameters.echo ? kAifEchoTable : 0;
  if (static_cast<int>(increments.stay.size()) != kAifMaxRun ||
      static_cast<int>(increments.leave.size()) != kAifMaxRun || increments.echo_stay.size() != echo_size ||
      increments.echo_leave.size() != echo_size) {
    throw PolicySpecError("policy '" + name + "': increments for " + std::to_string(kAifMaxRun) +
                          " run lengths needed");
  }
  return std::make_unique<AifPolicy>(name, spec, parameters, increments);
}

std::unique_ptr<TeamPolicy> MakeAifPolicy(const std::string& text, const EnvSpec& spec) {
  std::vector<std::string> parts;
  for (size_t start = 0;;) {
    const size_t colon = text.find(':', start);
    parts.push_back(text.substr(start, colon - start));
    if (colon == std::string::npos) break;
    start = colon + 1;
  }
  const std::string& kind = parts[0];
  if (parts.size() != 2 && parts.size() != 4) {
    throw PolicySpecError("policy '" + text + "': expected " + kind + ":P or " + kind + ":P:LAMBDA:KAPPA, e.g. " +
                          kind + ":0.9");
  }
  AifParameters parameters;
  parameters.echo = kind == "aif-echo";
  parameters.p = ParseNumber(text, parts[1], "threshold P", 0.0, 1.0, /*open=*/true);
  if (parts.size() >= 4) {
    parameters.lambda = ParseNumber(text, parts[2], "LAMBDA", 0.0, 2.0, false);
    parameters.kappa = ParseNumber(text, parts[3], "KAPPA", 0.0, 2.0, false);
  }
  if (parameters.lambda < 0) parameters.lambda = DefaultAifLambda(spec, parameters.echo);
  return MakeAifPolicy(text, spec, parameters, FitAifIncrements(spec, parameters));
}

}  // namespace marla
