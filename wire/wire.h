// The wire between marla-learner and marla-worker (messages in proto/marla/wire.proto):
// conversions between TrajectoryBatch and its message, the frame limits, and the ZeroMQ socket
// settings both ends share. What a received batch must pass before it is trained on is
// batch_check/trajectory_check.h.
#ifndef MARLA_WIRE_WIRE_H_
#define MARLA_WIRE_WIRE_H_

#include <cstdint>
#include <optional>
#include <string>
#include <zmq.hpp>

#include "env/env_spec.h"
#include "marla/wire.pb.h"
#include "wire/trajectory.h"

namespace marla {

inline constexpr uint32_t kProtocolVersion = 2;  // 2: TrajectoryData.anomaly
// Largest frame either side accepts (ZMQ_MAXMSGSIZE); a batch of 100k agent-steps at M = 10 is
// ~30 MB. Bigger frames are dropped by ZeroMQ before they are read.
inline constexpr int64_t kMaxFrameBytes = int64_t{64} << 20;
// Steps in one batch the learner accepts (independent of the frame limit, which is per byte).
inline constexpr int64_t kMaxBatchSteps = 1'000'000;

TrajectoryData ToWire(const TrajectoryBatch& batch, uint64_t sequence);
TrajectoryBatch FromWire(const TrajectoryData& data);  // call CheckTrajectoryData first (batch_check/)

// The largest frame a TrajectoryData of `steps` steps can take on the wire (used to refuse an
// oversized frame before it is parsed).
int64_t MaxTrajectoryFrameBytes(const EnvSpec& spec, int64_t steps);
// The session id of a serialised WorkerEnvelope, read from its first fields without parsing
// the body; nullopt when the frame does not start as Serialize() writes it.
std::optional<uint64_t> PeekSession(const void* frame, size_t size);

// Socket settings for both ends: bounded linger (termination never hangs on a dead peer),
// bounded frames, bounded queues, ZMTP heartbeats so a frozen peer is noticed.
void ConfigureSocket(zmq::socket_t& socket, int send_hwm, int recv_hwm);

// Serialises an envelope with the protocol version set.
std::string Serialize(LearnerEnvelope envelope);
std::string Serialize(WorkerEnvelope envelope);

}  // namespace marla

#endif  // MARLA_WIRE_WIRE_H_
