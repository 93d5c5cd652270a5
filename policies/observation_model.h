// What an actor observes beyond its own samples and the messages it received: under
// env.peer_evidence, the peer-evidence increments (PeerEvidenceModel, env/env_spec.h). They
// are fitted for a scenario, so a fit that changes (its episodes, the aif rule) would feed an old
// actor other observations; a checkpoint therefore stores the increments its actor was trained
// on (Checkpoint.observation_model), and every front end plays the actor on those.
#ifndef MARLA_POLICIES_OBSERVATION_MODEL_H_
#define MARLA_POLICIES_OBSERVATION_MODEL_H_

#include <memory>
#include <string>

#include "env/env_spec.h"
#include "marla/policy.pb.h"

namespace marla {

// The named step that gives a scenario its observation model: `spec` with the scenario's own
// peer-evidence increments attached (PeerEvidenceIncrements, policies/aif_policy.h: the first
// call for a scenario in a process fits them, seconds to a minute, interruptible), unless it
// has no peer evidence or carries a model already. Every env an actor trains or plays in
// without a checkpoint's model is made from this.
EnvSpec WithObservationModel(EnvSpec spec);

// The increments an env made from `spec` observes through: the attached model, else the
// scenario's own fit. Only for a spec with has_peer_evidence().
const PeerEvidenceModel& ObservedPeerEvidence(const EnvSpec& spec);

// `spec`'s observation model for a checkpoint: the increments when it has peer evidence, an
// empty message otherwise.
ObservationModel ObservationModelOf(const EnvSpec& spec);

// A checkpoint's model, checked (kPeerEvidenceMaxRun finite values each, and either no echo
// tables or kPeerEvidenceEchoTable values in each); throws std::invalid_argument naming what is wrong.
std::shared_ptr<const PeerEvidenceModel> PeerEvidenceModelFromProto(const ObservationModel& model);

// "" when the two models are equal, else the first run length at which they differ and both
// values, e.g. "stay[3]: 0.0812 here, 0.0807 in the checkpoint".
std::string PeerEvidenceDifference(const PeerEvidenceModel& ours, const PeerEvidenceModel& theirs);

}  // namespace marla

#endif  // MARLA_POLICIES_OBSERVATION_MODEL_H_
