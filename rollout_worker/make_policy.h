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
//
// A checkpoint's actor observes through the peer-evidence increments stored with it
// (common/observation_model.h; the policy's observation_model(), so SpecObservedBy gives the env
// to play it in). A checkpoint of a peer-evidence actor written without them (before checkpoints
// carried them) is refused, unless `refit_observation_model`: then it plays on this build's fit
// for the scenario, and a line on stderr says so.
std::unique_ptr<TeamPolicy> MakePolicy(const std::string& spec_string, const EnvSpec& spec, uint64_t seed,
                                       bool greedy = false, bool refit_observation_model = false);

}  // namespace marla

#endif  // MARLA_ROLLOUT_WORKER_MAKE_POLICY_H_
