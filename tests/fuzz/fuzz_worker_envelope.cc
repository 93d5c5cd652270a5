// libFuzzer: what the learner does with bytes from the network (learner_server.cc Handle):
// parse a WorkerEnvelope, check a trajectory batch against the default scenario, decode it.
#include <cstddef>
#include <cstdint>

#include "batch_check/trajectory_check.h"
#include "env/config.h"
#include "wire/wire.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const marla::EnvSpec spec = marla::MakeEnvSpec(marla::EnvConfig());
  (void)marla::PeekSession(data, size);  // read before parsing: must never crash either
  marla::WorkerEnvelope envelope;
  if (size == 0 || !envelope.ParseFromArray(data, static_cast<int>(size))) return 0;
  if (envelope.protocol_version() != marla::kProtocolVersion || !envelope.has_trajectories()) return 0;
  marla::BatchContext context;
  context.current_version = 1000;
  context.reward_shaping = 0.5;
  if (marla::CheckTrajectoryData(envelope.trajectories(), spec, context)) return 0;
  const marla::TrajectoryBatch batch = marla::FromWire(envelope.trajectories());
  // What the learner relies on after the check: consistent sizes.
  if (batch.observation.size() != static_cast<size_t>(batch.steps()) * spec.observation_size()) __builtin_trap();
  return 0;
}
