// BatchVerifier: what a batch that answers a grant must pass, after its session's bookkeeping
// (learner/session_table.h) and before it is trained on: the value checks of
// trajectory_check.h (shapes, ranges, sums, a version from the future), then its policy version
// against the mode's staleness bound, then its behaviour log-probabilities against the actor of that
// version (all steps or a random runtime.log_prob_audit_fraction of them, chosen by a generator
// the workers cannot predict). It keeps the actors of the versions whose data can still arrive.
#ifndef MARLA_BATCH_CHECK_BATCH_VERIFIER_H_
#define MARLA_BATCH_CHECK_BATCH_VERIFIER_H_

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <random>

#include "batch_check/trajectory_check.h"
#include "env/env_spec.h"
#include "marla/config.pb.h"
#include "marla/policy.pb.h"
#include "marla/wire.pb.h"
#include "policies/actor.h"
#include "wire/wire.h"

namespace marla {

class BatchVerifier {
 public:
  // `max_lag`: SessionTable::MaxLag(). `verify_behaviour` false skips the log-probability
  // recomputation (only to measure what it costs).
  BatchVerifier(const EnvSpec& spec, const PpoConfig& ppo, const RuntimeConfig& runtime, uint64_t max_lag,
                bool verify_behaviour);

  // The actor of policy `version`; versions more than max_lag older are forgotten.
  void Publish(uint64_t version, const ActorWeights& weights);

  enum class Verdict { kAccepted, kStale, kRefused };
  // `max_steps`: what the session's grant allows. kRefused fills *refusal (a counter name and
  // a detail for the log); kStale is a well-formed batch too old for the mode.
  Verdict Check(const TrajectoryData& data, uint64_t current_version, int64_t max_steps, BatchRefusal* refusal);

 private:
  EnvSpec spec_;
  double reward_shaping_, audit_fraction_;
  uint64_t max_lag_;
  bool verify_behaviour_;
  std::mt19937_64 audit_rng_{std::random_device{}()};                  // which steps are audited: unknown to workers
  std::map<uint64_t, std::shared_ptr<const ActorNetwork>> behaviour_;  // by policy version
};

}  // namespace marla

#endif  // MARLA_BATCH_CHECK_BATCH_VERIFIER_H_
