#include "common/wire.h"

#include <cmath>

namespace marla {

namespace {

template <typename Repeated>
void Assign(Repeated* out, const auto& values) {
  out->Assign(values.begin(), values.end());
}

std::optional<std::string> CheckFinite(const google::protobuf::RepeatedField<float>& values, const char* field) {
  for (int i = 0; i < values.size(); ++i) {
    if (!std::isfinite(values[i])) return std::string(field) + ": value " + std::to_string(i) + " is not finite";
  }
  return std::nullopt;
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
  batch.last.assign(data.last().begin(), data.last().end());
  batch.episodes = data.episodes();
  batch.bayes_risk_sum = data.bayes_risk_sum();
  batch.wrong_sum = data.wrong_sum();
  batch.samples_sum = data.samples_sum();
  return batch;
}

std::optional<std::string> CheckTrajectoryData(const TrajectoryData& data, const EnvSpec& spec,
                                               uint64_t current_version) {
  const int obs = spec.observation_size(), actions = spec.num_actions(), k_agents = spec.num_agents;
  if (data.observation_width() != obs) {
    return "observation_width: " + std::to_string(data.observation_width()) + ", the spec has " + std::to_string(obs);
  }
  if (data.num_actions() != actions) {
    return "num_actions: " + std::to_string(data.num_actions()) + ", the spec has " + std::to_string(actions);
  }
  if (data.num_agents() != k_agents) {
    return "num_agents: " + std::to_string(data.num_agents()) + ", the spec has " + std::to_string(k_agents);
  }
  if (data.policy_version() > current_version) {
    return "policy_version: " + std::to_string(data.policy_version()) + " is newer than the learner's " +
           std::to_string(current_version);
  }
  const int64_t steps = data.action_size();
  if (steps <= 0) return std::string("action: empty batch");
  if (steps > kMaxBatchSteps) return "action: " + std::to_string(steps) + " steps, more than " + std::to_string(kMaxBatchSteps);
  auto size_error = [&](const char* field, int64_t got, int64_t want) -> std::optional<std::string> {
    if (got == want) return std::nullopt;
    return std::string(field) + ": " + std::to_string(got) + " values for " + std::to_string(steps) + " steps (want " +
           std::to_string(want) + ")";
  };
  for (auto error : {size_error("observation", data.observation().size(), steps * obs),
                     size_error("state", data.state_size(), steps * obs * k_agents),
                     size_error("legal", static_cast<int64_t>(data.legal().size()), steps * actions),
                     size_error("agent", data.agent_size(), steps), size_error("log_prob", data.log_prob_size(), steps),
                     size_error("reward", data.reward_size(), steps),
                     size_error("last", static_cast<int64_t>(data.last().size()), steps)}) {
    if (error) return error;
  }
  for (auto error : {CheckFinite(data.observation(), "observation"), CheckFinite(data.state(), "state"),
                     CheckFinite(data.reward(), "reward"), CheckFinite(data.log_prob(), "log_prob")}) {
    if (error) return error;
  }
  const std::string& legal = data.legal();
  const std::string& last = data.last();
  for (int64_t t = 0; t < steps; ++t) {
    const int32_t a = data.action(static_cast<int>(t));
    if (a < 0 || a >= actions) return "action: value " + std::to_string(a) + " at step " + std::to_string(t) + " out of range";
    for (int i = 0; i < actions; ++i) {
      const char l = legal[static_cast<size_t>(t * actions + i)];
      if (l != 0 && l != 1) return "legal: byte at step " + std::to_string(t) + " is not 0 or 1";
    }
    if (legal[static_cast<size_t>(t * actions + a)] != 1) {
      return "action: " + std::to_string(a) + " at step " + std::to_string(t) + " was not legal";
    }
    const int32_t k = data.agent(static_cast<int>(t));
    if (k < 0 || k >= k_agents) return "agent: value " + std::to_string(k) + " at step " + std::to_string(t) + " out of range";
    if (data.log_prob(static_cast<int>(t)) > 1e-4f) return "log_prob: positive at step " + std::to_string(t);
    if (last[static_cast<size_t>(t)] != 0 && last[static_cast<size_t>(t)] != 1) {
      return "last: byte at step " + std::to_string(t) + " is not 0 or 1";
    }
  }
  if (last[static_cast<size_t>(steps - 1)] != 1) return std::string("last: the final agent trajectory does not end");
  if (data.episodes() <= 0 || data.episodes() > steps) {
    return "episodes: " + std::to_string(data.episodes()) + " for " + std::to_string(steps) + " steps";
  }
  for (double v : {data.bayes_risk_sum(), data.wrong_sum(), data.samples_sum()}) {
    if (!std::isfinite(v)) return "episode sums: " + std::to_string(v) + " is not finite";
  }
  return std::nullopt;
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
