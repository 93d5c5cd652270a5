#include "tests/integration/hostile_worker.h"

#include <stdexcept>

#include "env/config.h"
#include "policies/observation_model.h"
#include "wire/wire.h"

namespace marla {

using Clock = std::chrono::steady_clock;

HostileWorker::HostileWorker(const std::string& endpoint, const std::string& name, std::chrono::milliseconds timeout) {
  ConfigureSocket(socket_, 100, 100);
  socket_.connect(endpoint);
  WorkerEnvelope hello;
  hello.mutable_hello()->set_worker_name(name);
  hello.mutable_hello()->set_num_envs(16);
  SendEnvelope(hello);
  const auto deadline = Clock::now() + timeout;
  while (Clock::now() < deadline) {
    auto reply = Receive(std::chrono::milliseconds(100));
    if (!reply || !reply->has_assignment()) continue;
    const Assignment& a = reply->assignment();
    session_ = a.session();
    spec_ = MakeEnvSpec(a.config().env(), "assignment");
    actor_ = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(a.weights()));
    collector_ = std::make_unique<RolloutCollector>(WithObservationModel(*spec_), 16, a.stream_seed() ^ 0xBAD, 0,
                                                    a.config().ppo().reward_shaping());
    return;
  }
  throw std::runtime_error("HostileWorker: no assignment");
}

bool HostileWorker::WaitForGrant(std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  while (Clock::now() < deadline) {
    auto reply = Receive(std::chrono::milliseconds(100));
    if (!reply) {
      WorkerEnvelope heartbeat;
      heartbeat.set_session(session_);
      heartbeat.mutable_heartbeat()->set_policy_version(actor_->policy_version());
      SendEnvelope(heartbeat);
      continue;
    }
    if (!reply->has_grant()) continue;
    grant_ = reply->grant();
    if (grant_.has_weights()) actor_ = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(grant_.weights()));
    if (actor_->policy_version() == grant_.policy_version()) return true;
  }
  return false;
}

TrajectoryBatch HostileWorker::CollectHonestly() { return collector_->Collect(actor_, grant_.min_steps()); }

void HostileWorker::Send(TrajectoryData data) {
  data.set_sequence(++sequence_);
  WorkerEnvelope envelope;
  envelope.set_session(session_);
  *envelope.mutable_trajectories() = std::move(data);
  SendEnvelope(envelope);
}

void HostileWorker::SendEnvelope(const WorkerEnvelope& envelope) {
  socket_.send(zmq::buffer(Serialize(envelope)), zmq::send_flags::none);
}

std::optional<LearnerEnvelope> HostileWorker::Receive(std::chrono::milliseconds timeout) {
  zmq::pollitem_t item{socket_.handle(), 0, ZMQ_POLLIN, 0};
  zmq::poll(&item, 1, timeout);
  zmq::message_t message;
  if (!socket_.recv(message, zmq::recv_flags::dontwait)) return std::nullopt;
  LearnerEnvelope envelope;
  if (!envelope.ParseFromArray(message.data(), static_cast<int>(message.size()))) return std::nullopt;
  return envelope;
}

}  // namespace marla
