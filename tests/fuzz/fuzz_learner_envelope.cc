// libFuzzer: what a worker does with bytes from the learner (worker_client.cc): parse a
// LearnerEnvelope, validate an assignment's config, build the actor from weights.
#include <cstddef>
#include <cstdint>
#include <optional>

#include "env/config.h"
#include "policies/actor.h"
#include "policies/actor_policy.h"
#include "wire/wire.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  marla::LearnerEnvelope envelope;
  if (size == 0 || !envelope.ParseFromArray(data, static_cast<int>(size))) return 0;
  std::optional<marla::EnvSpec> spec;
  const marla::ActorWeights* weights = nullptr;
  try {
    if (envelope.has_assignment()) {
      spec = marla::MakeEnvSpec(envelope.assignment().config().env(), "fuzz");
      marla::ValidatedPpoConfig(envelope.assignment().config().ppo(), "fuzz");
      marla::ValidatedRuntimeConfig(envelope.assignment().config().runtime(), "fuzz");
      weights = &envelope.assignment().weights();
    } else if (envelope.has_grant() && envelope.grant().has_weights()) {
      weights = &envelope.grant().weights();
    }
    if (weights) {
      const marla::ActorNetwork actor = marla::ActorNetwork::FromProto(*weights);
      if (spec) marla::CheckActorFitsSpec(actor, *spec);
      // A network that was built must be safe to evaluate.
      std::vector<float> obs(static_cast<size_t>(actor.observation_size()), 0.5f);
      marla::ActorNetwork::RowMatrix logits;
      actor.Logits(obs.data(), 1, logits);
    }
  } catch (const marla::ConfigError&) {
  } catch (const marla::WeightsError&) {
  }
  return 0;
}
