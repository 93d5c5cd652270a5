// Evaluate: runs a team policy for a fixed number of episodes with common random numbers and
// summarises it. Episode n of seed S is the same episode (anomaly and noise streams) for every
// policy, so differences between policies are not sampling noise of the episodes themselves.
#ifndef MARLA_ROLLOUT_WORKER_EVALUATE_H_
#define MARLA_ROLLOUT_WORKER_EVALUATE_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "common/eval_stats.h"
#include "common/policy.h"

namespace marla {

struct EvalOptions {
  int64_t episodes = 10000;
  uint64_t seed = 1;
  int num_envs = 256;  // episodes stepped together; does not change the results
  // Called now and then with the number of finished episodes (for progress display).
  std::function<void(int64_t finished)> on_progress;
};

EvalSummary Evaluate(const EnvSpec& spec, TeamPolicy& policy, const EvalOptions& options);

// A policy from its spec string: the classical kinds of MakeClassicalPolicy, or
// "checkpoint:PATH" (a checkpoint file or a run directory) for a learned actor in decentralized
// execution, sampling its actions unless `greedy`. Throws PolicySpecError for anything it
// cannot make, saying why.
std::unique_ptr<TeamPolicy> MakePolicy(const std::string& spec_string, const EnvSpec& spec, uint64_t seed,
                                       bool greedy = false);

}  // namespace marla

#endif  // MARLA_ROLLOUT_WORKER_EVALUATE_H_
