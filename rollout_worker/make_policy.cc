#include "rollout_worker/make_policy.h"

#include <algorithm>
#include <vector>

#include "common/actor_policy.h"
#include "common/checkpoint_file.h"
#include "common/classical_policies.h"

namespace marla {

std::unique_ptr<TeamPolicy> MakePolicy(const std::string& text, const EnvSpec& spec, uint64_t seed, bool greedy) {
  const std::string prefix = "checkpoint:";
  if (text.rfind(prefix, 0) == 0) {
    const std::string path = text.substr(prefix.size());
    try {
      const std::string file = ResolveCheckpointPath(path);
      const Checkpoint checkpoint = ReadCheckpoint(file);
      auto network = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(checkpoint.actor()));
      return std::make_unique<ActorPolicy>(network, spec, greedy, DeriveSeed(seed, 0xE7A1),
                                           text + (greedy ? " (greedy)" : ""));
    } catch (const CheckpointError& e) {
      throw PolicySpecError("policy '" + text + "': " + e.what());
    } catch (const WeightsError& e) {
      throw PolicySpecError("policy '" + text + "': " + e.what());
    }
  }
  if (auto policy = MakeClassicalPolicy(text, spec, seed)) return policy;
  throw PolicySpecError(
      "unknown policy '" + text +
      "': expected threshold:P, random:P, fusion:P, aif:P or pooled:P with P in (0, 1), or checkpoint:PATH");
}

}  // namespace marla
