// The identity of a scenario: every EnvSpec field that changes what an agent does or how an
// episode is scored. The deployed field refuses an agent whose identity is not its own, and a
// checkpoint is refused on a scenario other than the one it was trained on (unless asked),
// naming the fields that differ, so an agent built for another prior, cost, horizon, access set
// or channel cannot play as if it belonged.
#ifndef MARLA_ENV_SCENARIO_IDENTITY_H_
#define MARLA_ENV_SCENARIO_IDENTITY_H_

#include <string>
#include <string_view>

#include "env/env_spec.h"

namespace marla {

// "name=value" lines in a fixed order, one per EnvSpec field (numbers round-trip exactly:
// %.17g; lists comma-separated; access sets per agent, '|' between agents).
std::string ScenarioIdentity(const EnvSpec& spec);

// "" when the identities are equal; otherwise each field that differs with both values (quoted
// and cut, since `theirs` may have come off the network), "; " between fields, e.g.
// `prior: the field's is "0.1,...", the agent's "0.5,..."` for ours_name "the field's" and
// theirs_name "the agent's".
std::string ScenarioDifference(std::string_view ours, std::string_view theirs,
                               const std::string& ours_name = "the field's",
                               const std::string& theirs_name = "the agent's");

}  // namespace marla

#endif  // MARLA_ENV_SCENARIO_IDENTITY_H_
