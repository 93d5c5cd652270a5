// The identity of a scenario as a deployed team checks it: every EnvSpec field that changes
// what an agent does or how an episode is scored. The field refuses an agent whose identity is
// not its own, naming the first field that differs, so an agent built for another prior, cost,
// horizon, access set or channel cannot join a team and score as if it belonged.
#ifndef MARLA_FIELD_SCENARIO_IDENTITY_H_
#define MARLA_FIELD_SCENARIO_IDENTITY_H_

#include <string>
#include <string_view>

#include "common/env_spec.h"

namespace marla {

// "name=value" lines in a fixed order, one per EnvSpec field (numbers round-trip exactly:
// %.17g; lists comma-separated; access sets per agent, '|' between agents).
std::string ScenarioIdentity(const EnvSpec& spec);

// "" when the identities are equal; otherwise which field differs and both values (quoted and
// cut, since `theirs` came off the network), e.g. "prior: the field's is 0.1,... , the agent's 0.5,...".
std::string ScenarioDifference(std::string_view ours, std::string_view theirs);

}  // namespace marla

#endif  // MARLA_FIELD_SCENARIO_IDENTITY_H_
