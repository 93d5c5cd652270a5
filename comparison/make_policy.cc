#include "comparison/make_policy.h"

#include <algorithm>
#include <cstdio>
#include <vector>

#include "env/config.h"
#include "env/scenario_identity.h"
#include "policies/actor_policy.h"
#include "policies/classical_policies.h"
#include "policies/observation_model.h"
#include "process/checkpoint_file.h"

namespace marla {

namespace {

// `spec` with the checkpoint's observation model attached (see MakePolicy).
EnvSpec ObservedByCheckpoint(const EnvSpec& spec, const Checkpoint& checkpoint, const std::string& text,
                             bool refit_observation_model) {
  EnvSpec observed = spec;
  if (!spec.has_peer_evidence()) return observed;
  if (checkpoint.has_observation_model() && checkpoint.observation_model().peer_evidence_stay_size() > 0) {
    try {
      observed.peer_evidence_model = PeerEvidenceModelFromProto(checkpoint.observation_model());
    } catch (const std::invalid_argument& e) {
      throw PolicySpecError("policy '" + text + "': " + e.what());
    }
    return observed;
  }
  if (!refit_observation_model) {
    throw PolicySpecError("policy '" + text +
                          "': the checkpoint holds no peer-evidence increments (written before checkpoints carried "
                          "what their actor observed), so its actor would observe through this build's fit, which "
                          "may differ from the one it was trained on; to play it on the refit anyway, pass "
                          "--refit-observation-model (marla eval, marla-agent) or refit_observation_model=True "
                          "(marla.policy)");
  }
  std::fprintf(stderr, "%s: playing on this build's peer-evidence fit for the scenario (--refit-observation-model)\n",
               text.c_str());
  return WithObservationModel(observed);
}

// The scenario the checkpoint was trained on (its config's env) against the one it is played in.
void CheckTrainedScenario(const EnvSpec& spec, const Checkpoint& checkpoint, const std::string& text,
                          bool other_scenario) {
  EnvSpec trained;
  try {
    trained = MakeEnvSpec(checkpoint.config().env(), text);
  } catch (const ConfigError& e) {
    throw PolicySpecError("policy '" + text + "': the checkpoint's own scenario is not valid: " + e.what());
  }
  const std::string difference =
      ScenarioDifference(ScenarioIdentity(spec), ScenarioIdentity(trained), "the scenario's", "the checkpoint's");
  if (difference.empty()) return;
  if (!other_scenario) {
    throw PolicySpecError("policy '" + text + "': trained on another scenario: " + difference +
                          "; to play it there anyway (a robustness study), pass --other-scenario (marla eval, "
                          "marla-agent) or other_scenario=True (marla.policy)");
  }
  std::fprintf(stderr, "%s: playing on another scenario than its own (--other-scenario): %s\n", text.c_str(),
               difference.c_str());
}

}  // namespace

std::unique_ptr<TeamPolicy> MakePolicy(const std::string& text, const EnvSpec& spec, uint64_t seed, bool greedy,
                                       const CheckpointPlay& play) {
  const std::string prefix = "checkpoint:";
  if (text.rfind(prefix, 0) == 0) {
    const std::string path = text.substr(prefix.size());
    try {
      const std::string file = ResolveCheckpointPath(path);
      const Checkpoint checkpoint = ReadCheckpoint(file);
      CheckTrainedScenario(spec, checkpoint, text, play.other_scenario);
      auto network = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(checkpoint.actor()));
      // An actor that does not fit the scenario (one trained without peer evidence, played with
      // it) is refused as such, naming the setting that plays it, before its increments are asked for.
      CheckActorFitsSpec(*network, spec);
      return std::make_unique<ActorPolicy>(network,
                                           ObservedByCheckpoint(spec, checkpoint, text, play.refit_observation_model),
                                           greedy, DeriveSeed(seed, 0xE7A1), text + (greedy ? " (greedy)" : ""));
    } catch (const CheckpointError& e) {
      throw PolicySpecError("policy '" + text + "': " + e.what());
    } catch (const WeightsError& e) {
      throw PolicySpecError("policy '" + text + "': " + e.what());
    }
  }
  if (auto policy = MakeClassicalPolicy(text, spec, seed)) return policy;
  throw PolicySpecError("unknown policy '" + text +
                        "': expected threshold:P, random:P, fusion:P, fusion-code:P, fusion-code-compact:P, aif:P, "
                        "aif-echo:P, pooled:P or pooled-code:P with P in (0, 1), "
                        "or checkpoint:PATH");
}

std::vector<std::string> ExpandSweep(const std::string& sweep) {
  std::vector<std::string> out;
  std::string kind;
  size_t start = 0;
  while (start <= sweep.size()) {
    size_t comma = sweep.find(',', start);
    if (comma == std::string::npos) comma = sweep.size();
    std::string item = sweep.substr(start, comma - start);
    start = comma + 1;
    if (item.empty()) continue;
    const size_t colon = item.find(':');
    if (colon == std::string::npos && !kind.empty()) {
      item = kind + ":" + item;
    } else if (colon != std::string::npos) {
      kind = item.substr(0, colon);
    }
    out.push_back(item);
  }
  return out;
}

}  // namespace marla
