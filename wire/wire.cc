#include "wire/wire.h"

#include <google/protobuf/io/coded_stream.h>

#include <algorithm>
#include <string>

namespace marla {

namespace {

template <typename Repeated>
void Assign(Repeated* out, const auto& values) {
  out->Assign(values.begin(), values.end());
}

}  // namespace

TrajectoryData ToWire(const TrajectoryBatch& batch, uint64_t sequence) {
  TrajectoryData data;
  data.set_sequence(sequence);
  data.set_policy_version(batch.policy_version);
  data.set_observation_width(batch.observation_size);
  data.set_num_actions(batch.num_actions);
  data.set_num_agents(batch.num_agents);
  Assign(data.mutable_observation(), batch.observation);
  Assign(data.mutable_state(), batch.state);
  data.set_legal(std::string(batch.legal.begin(), batch.legal.end()));
  Assign(data.mutable_action(), batch.action);
  Assign(data.mutable_agent(), batch.agent);
  Assign(data.mutable_log_prob(), batch.log_prob);
  Assign(data.mutable_reward(), batch.reward);
  Assign(data.mutable_anomaly(), batch.anomaly);
  data.set_last(std::string(batch.last.begin(), batch.last.end()));
  data.set_episodes(batch.episodes);
  data.set_bayes_risk_sum(batch.bayes_risk_sum);
  data.set_wrong_sum(batch.wrong_sum);
  data.set_samples_sum(batch.samples_sum);
  return data;
}

TrajectoryBatch FromWire(const TrajectoryData& data) {
  TrajectoryBatch batch;
  batch.observation_size = data.observation_width();
  batch.num_agents = data.num_agents();
  batch.state_size = data.observation_width() * data.num_agents();
  batch.num_actions = data.num_actions();
  batch.policy_version = data.policy_version();
  batch.observation.assign(data.observation().begin(), data.observation().end());
  batch.state.assign(data.state().begin(), data.state().end());
  batch.legal.assign(data.legal().begin(), data.legal().end());
  batch.action.assign(data.action().begin(), data.action().end());
  batch.agent.assign(data.agent().begin(), data.agent().end());
  batch.log_prob.assign(data.log_prob().begin(), data.log_prob().end());
  batch.reward.assign(data.reward().begin(), data.reward().end());
  batch.anomaly.assign(data.anomaly().begin(), data.anomaly().end());
  batch.last.assign(data.last().begin(), data.last().end());
  batch.episodes = data.episodes();
  batch.bayes_risk_sum = data.bayes_risk_sum();
  batch.wrong_sum = data.wrong_sum();
  batch.samples_sum = data.samples_sum();
  return batch;
}

int64_t MaxTrajectoryFrameBytes(const EnvSpec& spec, int64_t steps) {
  // Per step: observation and state floats, the legal and last bytes, action, agent and anomaly
  // varints (at most 5 bytes each), log_prob and reward floats; plus the envelope's fixed fields.
  const int64_t per_step =
      4 * (spec.observation_size() + spec.global_state_size()) + spec.num_actions() + 1 + 3 * 5 + 4 + 4;
  return 4096 + steps * per_step;
}

std::optional<uint64_t> PeekSession(const void* frame, size_t size) {
  google::protobuf::io::CodedInputStream in(static_cast<const uint8_t*>(frame),
                                            static_cast<int>(std::min<size_t>(size, 32)));
  for (int field = 0; field < 2; ++field) {
    const uint32_t tag = in.ReadTag();
    uint64_t value = 0;
    if (tag == 0) return std::nullopt;  // no tag can be read: not a protobuf message
    if (tag == (1u << 3)) {             // protocol_version, varint
      if (!in.ReadVarint64(&value)) return std::nullopt;
    } else if (tag == (2u << 3)) {  // session, varint
      if (!in.ReadVarint64(&value)) return std::nullopt;
      return value;
    } else {
      return uint64_t{0};  // the body follows at once: no session (a Hello)
    }
  }
  return uint64_t{0};
}

void ConfigureSocket(zmq::socket_t& socket, int send_hwm, int recv_hwm) {
  socket.set(zmq::sockopt::linger, 200);
  socket.set(zmq::sockopt::maxmsgsize, kMaxFrameBytes);
  socket.set(zmq::sockopt::sndhwm, send_hwm);
  socket.set(zmq::sockopt::rcvhwm, recv_hwm);
  socket.set(zmq::sockopt::heartbeat_ivl, 1000);
  socket.set(zmq::sockopt::heartbeat_timeout, 5000);
  socket.set(zmq::sockopt::heartbeat_ttl, 5000);
  socket.set(zmq::sockopt::reconnect_ivl, 100);
  socket.set(zmq::sockopt::reconnect_ivl_max, 2000);
}

std::string Serialize(LearnerEnvelope envelope) {
  envelope.set_protocol_version(kProtocolVersion);
  return envelope.SerializeAsString();
}

std::string Serialize(WorkerEnvelope envelope) {
  envelope.set_protocol_version(kProtocolVersion);
  return envelope.SerializeAsString();
}

}  // namespace marla
