// ppo.warm_start: a fresh learner's actor cloned from a classical policy before PPO starts.
#ifndef MARLA_LEARNER_WARM_START_H_
#define MARLA_LEARNER_WARM_START_H_

#include <cstdint>
#include <optional>
#include <string>

#include "env/env_spec.h"
#include "learner/ppo_learner.h"
#include "marla/config.pb.h"

namespace marla {

// Applies ppo.warm_start to a fresh learner (nothing for "" / "none"): demonstrations of the
// named classical policy, then Imitate. Throws ConfigError naming ppo.warm_start when the
// policy string is not a classical policy for this scenario.
std::optional<ImitationStats> WarmStart(PpoLearner& learner, const EnvSpec& spec, const PpoConfig& ppo, uint64_t seed);

// The classical policy ppo.warm_start names: "" for none ("" or "none"); for "auto", the best
// of fusion:P and aif:P (messages, K > 1, LEARNED declarations) or else threshold:P, over P
// in {0.7 .. 0.99}, on 2,000 episodes of seeds of their own; else the string itself.
std::string ResolveWarmStart(const PpoConfig& ppo, const EnvSpec& spec, uint64_t seed);

}  // namespace marla

#endif  // MARLA_LEARNER_WARM_START_H_
