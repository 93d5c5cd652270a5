// MakePolicy: every policy `marla eval` can run, by its spec string. Evaluate itself lives in
// common/eval_stats.h (the learner's warm start uses it too).
#ifndef MARLA_ROLLOUT_WORKER_MAKE_POLICY_H_
#define MARLA_ROLLOUT_WORKER_MAKE_POLICY_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "common/eval_stats.h"
#include "common/policy.h"

namespace marla {

// A policy from its spec string: the classical kinds of MakeClassicalPolicy, or
// "checkpoint:PATH" (a checkpoint file or a run directory) for a learned actor in decentralized
// execution, sampling its actions unless `greedy`. Throws PolicySpecError for anything it
// cannot make, saying why.
std::unique_ptr<TeamPolicy> MakePolicy(const std::string& spec_string, const EnvSpec& spec, uint64_t seed,
                                       bool greedy = false);

}  // namespace marla

#endif  // MARLA_ROLLOUT_WORKER_MAKE_POLICY_H_
