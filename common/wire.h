// The wire between marla-learner and marla-worker (messages in proto/marla/wire.proto):
// conversions between TrajectoryBatch and its message, the checks every received message must
// pass before it is used, and the ZeroMQ socket settings both ends share.
//
// Nothing received is trusted: CheckTrajectoryData refuses anything the learner could not train
// on (shapes that disagree with the spec, NaN or infinite values, illegal or out-of-range
// actions, agent trajectories that do not end) with a reason that names the field, so a bad
// message is counted and dropped, never trained on and never a crash.
#ifndef MARLA_COMMON_WIRE_H_
#define MARLA_COMMON_WIRE_H_

#include <cstdint>
#include <optional>
#include <string>
#include <zmq.hpp>

#include "common/env_spec.h"
#include "common/trajectory.h"
#include "marla/wire.pb.h"

namespace marla {

inline constexpr uint32_t kProtocolVersion = 1;
// Largest frame either side accepts (ZMQ_MAXMSGSIZE); a batch of 100k agent-steps at M = 10 is
// ~30 MB. Bigger frames are dropped by ZeroMQ before they are read.
inline constexpr int64_t kMaxFrameBytes = int64_t{64} << 20;
// Steps in one batch the learner accepts (independent of the frame limit, which is per byte).
inline constexpr int64_t kMaxBatchSteps = 1'000'000;

TrajectoryData ToWire(const TrajectoryBatch& batch, uint64_t sequence);
TrajectoryBatch FromWire(const TrajectoryData& data);  // call CheckTrajectoryData first

// nullopt when `data` is a batch the learner can train on for `spec`; otherwise why not, as
// "field: problem". `current_version` is the learner's policy version (a batch claiming a
// newer one is refused).
std::optional<std::string> CheckTrajectoryData(const TrajectoryData& data, const EnvSpec& spec,
                                               uint64_t current_version);

// Socket settings for both ends: bounded linger (termination never hangs on a dead peer),
// bounded frames, bounded queues, ZMTP heartbeats so a frozen peer is noticed.
void ConfigureSocket(zmq::socket_t& socket, int send_hwm, int recv_hwm);

// Serialises an envelope with the protocol version set.
std::string Serialize(LearnerEnvelope envelope);
std::string Serialize(WorkerEnvelope envelope);

}  // namespace marla

#endif  // MARLA_COMMON_WIRE_H_
