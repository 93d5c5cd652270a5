// HostileWorker: a client that speaks the worker protocol correctly (Hello, then one
// TrajectoryData per Grant with the granted policy version and the next sequence number) and
// sends batches collected honestly with the granted weights, which a test then poisons.
// Everything it sends is well formed; only the values lie. Waits are bounded by deadlines.
#ifndef MARLA_TESTS_INTEGRATION_HOSTILE_WORKER_H_
#define MARLA_TESTS_INTEGRATION_HOSTILE_WORKER_H_

#include <chrono>
#include <memory>
#include <optional>
#include <string>
#include <zmq.hpp>

#include "env/env_spec.h"
#include "marla/wire.pb.h"
#include "policies/actor.h"
#include "rollout_worker/collector.h"
#include "wire/trajectory.h"

namespace marla {

class HostileWorker {
 public:
  // Connects and joins; throws std::runtime_error without an Assignment within `timeout`.
  HostileWorker(const std::string& endpoint, const std::string& name, std::chrono::milliseconds timeout);

  // Waits for the next Grant (heartbeating meanwhile, as a worker does); false on timeout.
  bool WaitForGrant(std::chrono::milliseconds timeout);
  const Grant& grant() const { return grant_; }
  const EnvSpec& spec() const { return *spec_; }

  // Complete episodes collected with the granted weights: what an honest worker would send.
  TrajectoryBatch CollectHonestly();
  // Sends `data` with the worker session's next sequence number.
  void Send(TrajectoryData data);

 private:
  void SendEnvelope(const WorkerEnvelope& envelope);
  std::optional<LearnerEnvelope> Receive(std::chrono::milliseconds timeout);

  zmq::context_t context_{1};
  zmq::socket_t socket_{context_, zmq::socket_type::dealer};
  uint64_t session_ = 0, sequence_ = 0;
  std::optional<EnvSpec> spec_;
  std::shared_ptr<const ActorNetwork> actor_;
  std::unique_ptr<RolloutCollector> collector_;
  Grant grant_;
};

}  // namespace marla

#endif  // MARLA_TESTS_INTEGRATION_HOSTILE_WORKER_H_
