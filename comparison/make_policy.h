// MakePolicy: every policy `marla eval` can run, by its spec string. Evaluate itself lives in
// evaluation/eval_stats.h (the learner's warm start uses it too).
#ifndef MARLA_COMPARISON_MAKE_POLICY_H_
#define MARLA_COMPARISON_MAKE_POLICY_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "evaluation/eval_stats.h"
#include "evaluation/policy.h"

namespace marla {

// A policy from its spec string: the classical kinds of MakeClassicalPolicy, or
// "checkpoint:PATH" (a checkpoint file or a run directory) for a learned actor in decentralized
// execution, sampling its actions unless `greedy`. Throws PolicySpecError for anything it
// cannot make, saying why.
//
// A checkpoint's actor observes through the peer-evidence increments stored with it
// (policies/observation_model.h; the policy's observation_model(), so SpecObservedBy gives the env
// to play it in), and plays the scenario it was trained on: see CheckpointPlay.
struct CheckpointPlay {
  // A checkpoint of a peer-evidence actor written without its increments (before checkpoints
  // carried them) is refused; with this it plays on this build's fit for the scenario, and a
  // line on stderr says so.
  bool refit_observation_model = false;
  // A checkpoint played on a scenario other than the one in its config (env/scenario_identity.h:
  // another noise, cost, prior, horizon, channel, ...) is refused naming each field that differs;
  // with this it plays (a robustness study), the differences printed on stderr.
  bool other_scenario = false;
};

std::unique_ptr<TeamPolicy> MakePolicy(const std::string& spec_string, const EnvSpec& spec, uint64_t seed,
                                       bool greedy = false, const CheckpointPlay& play = {});

// Splits a sweep list; "threshold:0.9,0.99,fusion:0.99" -> threshold:0.9, threshold:0.99, fusion:0.99
// (a bare number keeps the kind before it). marla eval --sweep and marla.evaluate read it so.
std::vector<std::string> ExpandSweep(const std::string& sweep);

}  // namespace marla

#endif  // MARLA_COMPARISON_MAKE_POLICY_H_
