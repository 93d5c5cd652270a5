#include "policies/observation_model.h"

#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "policies/aif_policy.h"

namespace marla {

EnvSpec WithObservationModel(EnvSpec spec) {
  if (spec.has_peer_evidence() && !spec.peer_evidence_model) {
    // The fit lives in PeerEvidenceIncrements' cache for the whole process (a map's entries
    // stay put), so the spec holds it without owning it.
    spec.peer_evidence_model =
        std::shared_ptr<const PeerEvidenceModel>(std::shared_ptr<void>(), &PeerEvidenceIncrements(spec));
  }
  return spec;
}

const PeerEvidenceModel& ObservedPeerEvidence(const EnvSpec& spec) {
  return spec.peer_evidence_model ? *spec.peer_evidence_model : PeerEvidenceIncrements(spec);
}

ObservationModel ObservationModelOf(const EnvSpec& spec) {
  ObservationModel out;
  if (!spec.has_peer_evidence()) return out;
  const PeerEvidenceModel& model = ObservedPeerEvidence(spec);
  for (double v : model.stay) out.add_peer_evidence_stay(v);
  for (double v : model.leave) out.add_peer_evidence_leave(v);
  for (double v : model.echo_stay) out.add_peer_evidence_echo_stay(v);
  for (double v : model.echo_leave) out.add_peer_evidence_echo_leave(v);
  return out;
}

std::shared_ptr<const PeerEvidenceModel> PeerEvidenceModelFromProto(const ObservationModel& model) {
  const auto take = [](const google::protobuf::RepeatedField<double>& values, const char* name, int want) {
    if (values.size() != want) {
      throw std::invalid_argument(std::string("observation_model.") + name + " has " + std::to_string(values.size()) +
                                  " values, want " + std::to_string(want));
    }
    std::vector<double> out(values.begin(), values.end());
    for (size_t r = 0; r < out.size(); ++r) {
      if (!std::isfinite(out[r]) || std::abs(out[r]) > 100.0) {
        throw std::invalid_argument(std::string("observation_model.") + name + "[" + std::to_string(r) +
                                    "] = " + std::to_string(out[r]) + ": not a log-likelihood ratio");
      }
    }
    return out;
  };
  auto out = std::make_shared<PeerEvidenceModel>();
  out->stay = take(model.peer_evidence_stay(), "peer_evidence_stay", kPeerEvidenceMaxRun);
  out->leave = take(model.peer_evidence_leave(), "peer_evidence_leave", kPeerEvidenceMaxRun);
  // Echo tables: none (a plain model, as every checkpoint before them) or both whole.
  const bool echo = model.peer_evidence_echo_stay_size() > 0 || model.peer_evidence_echo_leave_size() > 0;
  if (echo) {
    out->echo_stay = take(model.peer_evidence_echo_stay(), "peer_evidence_echo_stay", kPeerEvidenceEchoTable);
    out->echo_leave = take(model.peer_evidence_echo_leave(), "peer_evidence_echo_leave", kPeerEvidenceEchoTable);
  }
  return out;
}

std::string PeerEvidenceDifference(const PeerEvidenceModel& ours, const PeerEvidenceModel& theirs) {
  const std::pair<const char*, std::pair<const std::vector<double>*, const std::vector<double>*>> parts[] = {
      {"stay", {&ours.stay, &theirs.stay}},
      {"leave", {&ours.leave, &theirs.leave}},
      {"echo_stay", {&ours.echo_stay, &theirs.echo_stay}},
      {"echo_leave", {&ours.echo_leave, &theirs.echo_leave}}};
  for (const auto& [name, pair] : parts) {
    const auto& [a, b] = pair;
    if (a->size() != b->size()) return std::string(name) + ": different lengths";
    for (size_t r = 0; r < a->size(); ++r) {
      if ((*a)[r] != (*b)[r]) {
        char text[160];
        std::snprintf(text, sizeof text, "%s[%zu]: %.6g here, %.6g in the checkpoint", name, r, (*a)[r], (*b)[r]);
        return text;
      }
    }
  }
  return "";
}

}  // namespace marla
