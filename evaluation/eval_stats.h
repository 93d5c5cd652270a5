// EvalStats: per-episode records of an evaluation and their summary with 95% confidence
// intervals. Records are kept by episode index and summarised in that order, so the numbers do
// not depend on how many environments ran in parallel or in which order episodes finished.
#ifndef MARLA_EVALUATION_EVAL_STATS_H_
#define MARLA_EVALUATION_EVAL_STATS_H_

#include <atomic>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "env/env_spec.h"
#include "env/vec_env.h"
#include "evaluation/policy.h"

namespace marla {

struct MeanCi {
  double mean = 0.0;
  double ci95 = 0.0;  // half-width of the 95% interval
};

// Mean and 95% normal-approximation half-width of a sample.
MeanCi MeanWithCi(const std::vector<double>& values);
// Proportion successes / n with the half-width of its 95% Wilson score interval (the larger
// side), which stays honest near 0 and 1 where the normal approximation collapses to 0.
MeanCi ProportionWithCi(int64_t successes, int64_t n);

struct AgentSummary {
  MeanCi error_rate;
  MeanCi avg_samples;
};

struct EvalSummary {
  std::string policy;
  int64_t episodes = 0;
  MeanCi bayes_risk;
  std::vector<AgentSummary> agents;
  MeanCi team_error_rate;      // episodes with at least one wrong declaration
  MeanCi horizon_rate;         // episodes where the horizon stopped some agent
  MeanCi anomaly_missed_rate;  // episodes where no agent named the anomaly itself
  bool centralized = false;    // the policy pooled raw observations (no rate-limited channel)
  int message_bits = 0;        // bits per message of the env's scheme
  double message_bits_per_episode = 0.0;
  double agent_steps = 0.0;                // total agent-steps (samples + stops) simulated
  std::vector<double> episode_bayes_risk;  // team cost of each episode, in episode order
};

// Mean and 95% half-width of a's team cost minus b's, episode by episode. With common random
// numbers (the same seed) this is much tighter than comparing the two intervals: the episodes'
// own luck cancels. Throws std::invalid_argument if the two did not run the same episodes.
MeanCi PairedDifference(const EvalSummary& a, const EvalSummary& b);

// The most episodes one evaluation keeps: each costs (13 + 5K) bytes here and 8 more in the
// summary, so 10^8 at K = 8 is about 6 GB.
inline constexpr int64_t kMaxEvalEpisodes = 100'000'000;

class EvalStats {
 public:
  // Throws std::invalid_argument unless 1 <= episodes <= kMaxEvalEpisodes.
  EvalStats(const EnvSpec& spec, int64_t episodes);
  // Records every episode finished in the env's last step.
  void AddFinished(const VecEnv& env);
  int64_t recorded() const { return recorded_; }
  EvalSummary Summarize(const std::string& policy) const;

 private:
  EnvSpec spec_;
  int64_t episodes_;
  int64_t recorded_ = 0;
  std::vector<uint8_t> seen_;
  std::vector<double> bayes_risk_;
  std::vector<uint8_t> team_wrong_, horizon_, missed_;
  std::vector<int> samples_;      // [episode * K + k]
  std::vector<uint8_t> correct_;  // [episode * K + k]
};

// Evaluate: runs a team policy for a fixed number of episodes with common random numbers and
// summarises it. Episode n of seed S is the same episode (anomaly and noise streams) for every
// policy, so differences between policies are not sampling noise of the episodes themselves.
struct EvalOptions {
  int64_t episodes = 10000;
  uint64_t seed = 1;
  int num_envs = 256;  // episodes stepped together; does not change the results
  // Called now and then with the number of finished episodes (for progress display).
  std::function<void(int64_t finished)> on_progress;
  // When set and it reads true, Evaluate throws Interrupted (process/stop_signal.h).
  const std::atomic<bool>* stop = nullptr;
};

EvalSummary Evaluate(const EnvSpec& spec, TeamPolicy& policy, const EvalOptions& options);

}  // namespace marla

#endif  // MARLA_EVALUATION_EVAL_STATS_H_
