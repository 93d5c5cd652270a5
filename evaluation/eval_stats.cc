#include "evaluation/eval_stats.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "process/stop_signal.h"

namespace marla {

MeanCi MeanWithCi(const std::vector<double>& values) {
  MeanCi out;
  const size_t n = values.size();
  if (n == 0) return out;
  double sum = 0.0;
  for (double v : values) sum += v;
  out.mean = sum / n;
  if (n < 2) return out;
  double ss = 0.0;
  for (double v : values) ss += (v - out.mean) * (v - out.mean);
  out.ci95 = 1.959964 * std::sqrt(ss / (n - 1) / n);
  return out;
}

MeanCi ProportionWithCi(int64_t successes, int64_t n) {
  MeanCi out;
  if (n <= 0) return out;
  const double z = 1.959964, p = static_cast<double>(successes) / n;
  const double denom = 1.0 + z * z / n;
  const double centre = (p + z * z / (2.0 * n)) / denom;
  const double half = z * std::sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n)) / denom;
  out.mean = p;
  out.ci95 = std::max(centre + half - p, p - (centre - half));
  return out;
}

EvalStats::EvalStats(const EnvSpec& spec, int64_t episodes) : spec_(spec), episodes_(episodes) {
  if (episodes < 1 || episodes > kMaxEvalEpisodes) {
    throw std::invalid_argument("episodes = " + std::to_string(episodes) + ": must be 1 to " +
                                std::to_string(kMaxEvalEpisodes) +
                                " (every episode's cost is kept for paired differences)");
  }
  const size_t n = episodes, k = spec.num_agents;
  seen_.assign(n, 0);
  bayes_risk_.assign(n, 0.0);
  team_wrong_.assign(n, 0);
  horizon_.assign(n, 0);
  missed_.assign(n, 0);
  samples_.assign(n * k, 0);
  correct_.assign(n * k, 0);
}

void EvalStats::AddFinished(const VecEnv& env) {
  const int k_agents = spec_.num_agents;
  for (int f = 0; f < env.finished_count(); ++f) {
    const VecEnv::Finished& fin = env.finished(f);
    if (fin.episode < 0 || fin.episode >= episodes_ || seen_[fin.episode]) {
      throw std::logic_error("EvalStats: unexpected episode " + std::to_string(fin.episode));
    }
    const size_t n = fin.episode;
    seen_[n] = 1;
    ++recorded_;
    bayes_risk_[n] = fin.bayes_risk;
    team_wrong_[n] = fin.wrong > 0;
    horizon_[n] = fin.horizon_stopped > 0;
    bool named = false;
    for (int k = 0; k < k_agents; ++k) {
      const int32_t d = env.finished_declaration(f, k);
      samples_[n * k_agents + k] = env.finished_samples(f, k);
      correct_[n * k_agents + k] = spec_.DeclarationCorrect(k, d, fin.anomaly);
      named |= d == fin.anomaly;
    }
    missed_[n] = !named;
  }
}

MeanCi PairedDifference(const EvalSummary& a, const EvalSummary& b) {
  if (a.episode_bayes_risk.size() != b.episode_bayes_risk.size() || a.episode_bayes_risk.empty()) {
    throw std::invalid_argument("PairedDifference: " + a.policy + " has " +
                                std::to_string(a.episode_bayes_risk.size()) + " episode costs, " + b.policy + " " +
                                std::to_string(b.episode_bayes_risk.size()));
  }
  std::vector<double> diff(a.episode_bayes_risk.size());
  for (size_t n = 0; n < diff.size(); ++n) diff[n] = a.episode_bayes_risk[n] - b.episode_bayes_risk[n];
  return MeanWithCi(diff);
}

EvalSummary EvalStats::Summarize(const std::string& policy) const {
  if (recorded_ != episodes_) {
    throw std::logic_error("EvalStats: " + std::to_string(recorded_) + " of " + std::to_string(episodes_) +
                           " episodes recorded");
  }
  EvalSummary out;
  out.policy = policy;
  out.episodes = episodes_;
  out.bayes_risk = MeanWithCi(bayes_risk_);
  out.episode_bayes_risk = bayes_risk_;
  const int k_agents = spec_.num_agents;
  int64_t team_wrong = 0, horizon = 0, missed = 0;
  double total_samples = 0.0;
  for (int64_t n = 0; n < episodes_; ++n) {
    team_wrong += team_wrong_[n];
    horizon += horizon_[n];
    missed += missed_[n];
  }
  std::vector<double> samples(episodes_);
  for (int k = 0; k < k_agents; ++k) {
    int64_t wrong = 0;
    for (int64_t n = 0; n < episodes_; ++n) {
      samples[n] = samples_[n * k_agents + k];
      total_samples += samples[n];
      wrong += !correct_[n * k_agents + k];
    }
    out.agents.push_back({ProportionWithCi(wrong, episodes_), MeanWithCi(samples)});
  }
  out.team_error_rate = ProportionWithCi(team_wrong, episodes_);
  out.horizon_rate = ProportionWithCi(horizon, episodes_);
  out.anomaly_missed_rate = ProportionWithCi(missed, episodes_);
  out.message_bits = spec_.message_bits();
  // Every sampling step sends one message, and the stop sends the declaration once.
  const double messages = total_samples + static_cast<double>(k_agents) * episodes_;
  out.message_bits_per_episode = episodes_ ? out.message_bits * messages / episodes_ : 0.0;
  out.agent_steps = messages;
  return out;
}

EvalSummary Evaluate(const EnvSpec& spec, TeamPolicy& policy, const EvalOptions& options) {
  if (options.episodes < 1) throw std::invalid_argument("Evaluate: episodes must be >= 1");
  const int envs = static_cast<int>(std::min<int64_t>(std::max(1, options.num_envs), options.episodes));
  VecEnv env(SpecObservedBy(spec, policy), envs, options.seed, options.episodes);
  EvalStats stats(spec, options.episodes);
  const size_t slots = static_cast<size_t>(envs) * spec.num_agents;
  std::vector<int32_t> actions(slots, 0), declarations(slots, kRuleDeclaration);
  int64_t last_report = 0;
  while (env.any_live()) {
    if (options.stop && options.stop->load()) {
      throw Interrupted("evaluation of " + policy.name() + " stopped after " + std::to_string(stats.recorded()) +
                        " of " + std::to_string(options.episodes) + " episodes");
    }
    policy.Act(env, actions, declarations);
    env.Step(actions, declarations);
    stats.AddFinished(env);
    if (options.on_progress && stats.recorded() - last_report >= 10000) {
      last_report = stats.recorded();
      options.on_progress(last_report);
    }
  }
  if (options.on_progress) options.on_progress(stats.recorded());
  EvalSummary summary = stats.Summarize(policy.name());
  summary.centralized = !policy.decentralized();
  return summary;
}

}  // namespace marla
