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

// Counts of stay/leave events by run length and by whether the run's process was the anomaly.
struct EventCounts {
  std::vector<double> stay_anomalous, leave_anomalous, stay_normal, leave_normal;
  EventCounts()
      : stay_anomalous(kAifMaxRun, 0),
        leave_anomalous(kAifMaxRun, 0),
        stay_normal(kAifMaxRun, 0),
        leave_normal(kAifMaxRun, 0) {}
};

class AifPolicy : public TeamPolicy {
 public:
  AifPolicy(std::string name, const EnvSpec& spec, const AifParameters& parameters, AifIncrements increments)
      : name_(std::move(name)),
        parameters_(parameters),
        increments_(std::move(increments)),
        log_confusion_(DeclarationLogConfusion(spec, parameters.p)) {}

  std::string name() const override { return name_; }
  void set_recorder(EventCounts* counts) { counts_ = counts; }

  void Act(const VecEnv& env, std::span<int32_t> actions, std::span<int32_t> declarations) override {
    const int k_agents = env.num_agents(), m = env.num_processes();
    const size_t slots = static_cast<size_t>(env.num_envs()) * k_agents;
    if (evidence_.size() != slots * m) {
      evidence_.assign(slots * m, 0.0);
      previous_.assign(slots * k_agents, -1);
      run_.assign(slots * k_agents, 0);
      folded_.assign(slots * k_agents, 0);
      episode_.assign(env.num_envs(), -1);
      belief_.assign(m, 0.0);
    }
    const bool messages = env.spec().messages == LAST_ACTION;
    ForEachLiveEnv(env, [&](int e) {
      if (episode_[e] == env.episode_index(e)) return;
      episode_[e] = env.episode_index(e);  // a new episode: forget the last one's evidence
      for (int k = 0; k < k_agents; ++k) {
        const size_t s = static_cast<size_t>(e) * k_agents + k;
        std::fill_n(&evidence_[s * m], m, 0.0);
        std::fill_n(&previous_[s * k_agents], k_agents, -1);
        std::fill_n(&run_[s * k_agents], k_agents, 0);
        std::fill_n(&folded_[s * k_agents], k_agents, 0);
      }
    });
    ForEachActiveSlot(env, [&](int s, int e, int k) {
      if (messages) Read(env, e, k);
      Decide(env, s, actions, declarations);
    });
  }

 private:
  // Folds what agent k of env e received this step into its peer evidence. While a peer is
  // active its message is new every round (what it did at one earlier step). Events (stay or
  // leave) are read between consecutive sampling messages that arrived: a round with nothing
  // received changes nothing, and the next sample that arrives is compared with the last one.
  void Read(const VecEnv& env, int e, int k) {
    const int k_agents = env.num_agents(), m = env.num_processes();
    const size_t s = static_cast<size_t>(e) * k_agents + k;
    double* evidence = &evidence_[s * m];
    for (int j = 0; j < k_agents; ++j) {
      if (j == k) continue;
      const int32_t symbol = env.received_symbol(static_cast<int>(s), j);
      const size_t sj = s * k_agents + j;
      if (symbol == kNoMessage) {
        continue;  // lost or late: the event is read at the next sample that arrives
      } else if (symbol < m) {
        int judged = -1, r = 0;
        bool stay = false;
        const double increment = ReadPeerSample(increments_, symbol, previous_[sj], run_[sj], &judged, &stay, &r);
        if (judged < 0) continue;
        evidence[judged] += increment;
        if (counts_) {
          const bool anomalous = judged == env.anomaly(e);  // fitting only: its own episodes
          (stay ? (anomalous ? counts_->stay_anomalous : counts_->stay_normal)
                : (anomalous ? counts_->leave_anomalous : counts_->leave_normal))[r] += 1;
        }
      } else if (symbol >= m && !folded_[sj]) {
        const int d = symbol - m;  // 0..M-1 a process, M "not mine"
        const double* lc = &log_confusion_[(static_cast<size_t>(j) * (m + 1) + d) * m];
        for (int h = 0; h < m; ++h) evidence[h] += lc[h];
        folded_[sj] = 1;
      }
    }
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
  EventCounts* counts_ = nullptr;
  std::vector<double> evidence_, belief_;  // evidence_: [slot * M + i], the peers' evidence
  std::vector<int> previous_, run_;        // [slot * K + j]: peer j's last process and its run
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

double DefaultAifLambda(const EnvSpec& spec) { return spec.num_agents <= 2 ? 0.7 : 0.35; }

AifIncrements FitAifIncrements(const EnvSpec& spec_in, const AifParameters& parameters_in) {
  AifParameters parameters = parameters_in;
  if (parameters.lambda < 0) parameters.lambda = DefaultAifLambda(spec_in);
  AifIncrements increments{std::vector<double>(kAifMaxRun, 0.0), std::vector<double>(kAifMaxRun, 0.0)};
  if (spec_in.messages != LAST_ACTION || spec_in.num_agents < 2) return increments;  // nothing to read
  EnvSpec spec = spec_in;
  spec.peer_evidence = false;  // the rule needs no observation feature (and fitting needs none)
  for (int round = 0; round < kAifFitRounds; ++round) {
    AifPolicy policy("aif-fit", spec, parameters, increments);
    EventCounts counts;
    policy.set_recorder(&counts);
    EvalOptions options;
    options.episodes = kAifFitEpisodes;
    options.seed = DeriveSeed(kFitStream, static_cast<uint64_t>(round));
    options.stop = &StopFlag();
    try {
      Evaluate(spec, policy, options);
    } catch (const Interrupted&) {
      throw Interrupted("stopped while fitting the aif increments for " + spec_in.Describe());
    }
    for (int r = 0; r < kAifMaxRun; ++r) {
      const double stay_a = (counts.stay_anomalous[r] + 1) / (counts.stay_anomalous[r] + counts.leave_anomalous[r] + 2);
      const double stay_n = (counts.stay_normal[r] + 1) / (counts.stay_normal[r] + counts.leave_normal[r] + 2);
      increments.stay[r] = parameters.lambda * std::log(stay_a / stay_n);
      increments.leave[r] = parameters.lambda * std::log((1 - stay_a) / (1 - stay_n));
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
    it = cache.emplace(key, FitAifIncrements(spec, parameters)).first;
  }
  return it->second;
}

std::unique_ptr<TeamPolicy> MakeAifPolicy(const std::string& name, const EnvSpec& spec, const AifParameters& parameters,
                                          const AifIncrements& increments) {
  if (static_cast<int>(increments.stay.size()) != kAifMaxRun ||
      static_cast<int>(increments.leave.size()) != kAifMaxRun) {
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
  if (parts.size() != 2 && parts.size() != 4) {
    throw PolicySpecError("policy '" + text + "': expected aif:P or aif:P:LAMBDA:KAPPA, e.g. aif:0.9");
  }
  AifParameters parameters;
  parameters.p = ParseNumber(text, parts[1], "threshold P", 0.0, 1.0, /*open=*/true);
  if (parts.size() == 4) {
    parameters.lambda = ParseNumber(text, parts[2], "LAMBDA", 0.0, 2.0, false);
    parameters.kappa = ParseNumber(text, parts[3], "KAPPA", 0.0, 2.0, false);
  }
  if (parameters.lambda < 0) parameters.lambda = DefaultAifLambda(spec);
  return MakeAifPolicy(text, spec, parameters, FitAifIncrements(spec, parameters));
}

}  // namespace marla
