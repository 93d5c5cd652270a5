// The classical team policies by their spec strings (the rules are described in
// evaluation/policy.h; aif's own header is policies/aif_policy.h).
#ifndef MARLA_POLICIES_CLASSICAL_POLICIES_H_
#define MARLA_POLICIES_CLASSICAL_POLICIES_H_

#include <cstdint>
#include <memory>
#include <string>

#include "env/env_spec.h"
#include "evaluation/policy.h"

namespace marla {

// Parses "threshold:P", "random:P", "fusion:P", "fusion-code:P", "fusion-code-compact:P", "aif:P", "pooled:P",
// "pooled-code:P" with P in (0, 1). `seed` feeds the random policy's per-episode streams. Throws PolicySpecError naming
// the offending part. Returns nullptr for a kind it does not know (so callers can try others).
std::unique_ptr<TeamPolicy> MakeClassicalPolicy(const std::string& spec_string, const EnvSpec& spec, uint64_t seed);

}  // namespace marla

#endif  // MARLA_POLICIES_CLASSICAL_POLICIES_H_
