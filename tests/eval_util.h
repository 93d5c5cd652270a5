// Tests' shorthand for evaluating a policy given by its spec string (comparison/make_policy.h)
// on `episodes` episodes of `seed`, with `num_envs` environments stepped together.
#ifndef MARLA_TESTS_EVAL_UTIL_H_
#define MARLA_TESTS_EVAL_UTIL_H_

#include <cstdint>
#include <string>

#include "comparison/make_policy.h"
#include "evaluation/eval_stats.h"

namespace marla::testing {

inline EvalSummary EvalPolicy(const EnvSpec& spec, const std::string& policy, int64_t episodes, uint64_t seed,
                              int num_envs = EvalOptions().num_envs) {
  auto p = MakePolicy(policy, spec, seed);
  EvalOptions options;
  options.episodes = episodes;
  options.seed = seed;
  options.num_envs = num_envs;
  return Evaluate(spec, *p, options);
}

}  // namespace marla::testing

#endif  // MARLA_TESTS_EVAL_UTIL_H_
