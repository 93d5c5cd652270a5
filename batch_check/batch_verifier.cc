#include "batch_check/batch_verifier.h"

#include <string>

namespace marla {

BatchVerifier::BatchVerifier(const EnvSpec& spec, const PpoConfig& ppo, const RuntimeConfig& runtime, uint64_t max_lag,
                             bool verify_behaviour)
    : spec_(spec),
      reward_shaping_(ppo.reward_shaping()),
      audit_fraction_(runtime.log_prob_audit_fraction()),
      max_lag_(max_lag),
      verify_behaviour_(verify_behaviour) {}

void BatchVerifier::Publish(uint64_t version, const ActorWeights& weights) {
  behaviour_[version] = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(weights));
  while (!behaviour_.empty() && behaviour_.begin()->first + max_lag_ < version) behaviour_.erase(behaviour_.begin());
}

BatchVerifier::Verdict BatchVerifier::Check(const TrajectoryData& data, uint64_t current_version, int64_t max_steps,
                                            BatchRefusal* refusal) {
  BatchContext context;
  context.current_version = current_version;
  context.reward_shaping = reward_shaping_;
  context.max_steps = max_steps;
  if (auto refused = CheckTrajectoryData(data, spec_, context)) {  // garbage is refused, even if late
    *refusal = *refused;
    return Verdict::kRefused;
  }
  const uint64_t version = data.policy_version();
  if (current_version - version > max_lag_) return Verdict::kStale;
  if (!verify_behaviour_) return Verdict::kAccepted;
  auto behaviour = behaviour_.find(version);
  if (behaviour == behaviour_.end()) {
    *refusal = {"unverifiable_version", "policy v" + std::to_string(version) +
                                            " is no longer held, so its log-probabilities cannot be checked"};
    return Verdict::kRefused;
  }
  if (auto refused = CheckBehaviourLogProbs(data, *behaviour->second, audit_fraction_, audit_rng_())) {
    *refusal = *refused;
    return Verdict::kRefused;
  }
  return Verdict::kAccepted;
}

}  // namespace marla
