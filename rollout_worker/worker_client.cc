#include "rollout_worker/worker_client.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <memory>
#include <optional>
#include <random>
#include <thread>
#include <zmq.hpp>

#include "env/config.h"
#include "policies/actor.h"
#include "policies/actor_policy.h"
#include "policies/observation_model.h"
#include "rollout_worker/collector.h"
#include "wire/curve.h"
#include "wire/wire.h"

namespace marla {
namespace {

using Clock = std::chrono::steady_clock;

bool Stopped(const WorkerOptions& o) { return o.stop && o.stop->load(); }

class Worker {
 public:
  explicit Worker(const WorkerOptions& options) : options_(options) {
    std::random_device device;
    incarnation_ = (static_cast<uint64_t>(device()) << 32) ^ device();
  }

  WorkerReport Run() {
    int backoff = options_.join_retry_ms;
    while (!Stopped(options_)) {
      Connect();
      const Outcome outcome = Session(backoff);
      if (outcome == Outcome::kFinished) return report_;
      if (outcome == Outcome::kRebuild) {
        spdlog::warn("no word from the learner at {} for {} ms: reconnecting", options_.learner,
                     options_.learner_timeout_ms);
        Sleep(backoff);
        backoff = std::min(backoff * 2, options_.max_backoff_ms);
      } else {
        backoff = options_.join_retry_ms;
      }
    }
    report_.reason = "stopped by signal";
    return report_;
  }

 private:
  enum class Outcome { kFinished, kRejoin, kRebuild };

  void Connect() {
    socket_.reset();
    socket_ = std::make_unique<zmq::socket_t>(context_, zmq::socket_type::dealer);
    ConfigureSocket(*socket_, 8, 100);
    if (!options_.curve_secret.empty()) MakeCurveClient(*socket_, options_.curve_secret, options_.server_public);
    // Sends fail visibly while no learner is connected instead of queueing stale data for the
    // next one (a DEALER otherwise queues them silently).
    socket_->set(zmq::sockopt::immediate, 1);
    socket_->connect(options_.learner);
    last_heard_ = Clock::now();
  }

  void Sleep(int ms) {
    // Sleep in short slices so a signal is honoured quickly.
    const auto until = Clock::now() + std::chrono::milliseconds(ms);
    while (!Stopped(options_) && Clock::now() < until) {
      std::this_thread::sleep_for(std::chrono::milliseconds(std::min(ms, 50)));
    }
  }

  bool SendEnvelope(const WorkerEnvelope& envelope) {
    const std::string bytes = Serialize(envelope);
    try {
      if (socket_->send(zmq::buffer(bytes), zmq::send_flags::dontwait)) return true;
    } catch (const zmq::error_t&) {
    }
    ++report_.send_failures;
    return false;
  }

  // Waits up to `ms` for one message from the learner; nullopt on timeout or a bad message.
  std::optional<LearnerEnvelope> Receive(int ms) {
    zmq::pollitem_t item{socket_->handle(), 0, ZMQ_POLLIN, 0};
    try {
      zmq::poll(&item, 1, std::chrono::milliseconds(ms));
    } catch (const zmq::error_t& e) {
      if (e.num() != EINTR) throw;
      return std::nullopt;  // a signal: the caller looks at the stop flag
    }
    zmq::message_t frame;
    if (!(item.revents & ZMQ_POLLIN) || !socket_->recv(frame, zmq::recv_flags::dontwait)) return std::nullopt;
    while (socket_->get(zmq::sockopt::rcvmore)) {  // drain any extra frames
      zmq::message_t extra;
      if (!socket_->recv(extra, zmq::recv_flags::dontwait)) break;
    }
    last_heard_ = Clock::now();
    LearnerEnvelope envelope;
    if (frame.size() == 0 || !envelope.ParseFromArray(frame.data(), static_cast<int>(frame.size())) ||
        envelope.protocol_version() != kProtocolVersion) {
      ++report_.bad_messages;
      spdlog::warn("ignored a message from the learner that is not a protocol-{} LearnerEnvelope ({} bytes)",
                   kProtocolVersion, frame.size());
      return std::nullopt;
    }
    return envelope;
  }

  void SayGoodbye(uint64_t session, const std::string& reason) {
    if (session == 0) return;
    WorkerEnvelope goodbye;
    goodbye.set_session(session);
    goodbye.mutable_goodbye()->set_reason(reason);
    SendEnvelope(goodbye);
  }

  bool SilentTooLong() const {
    return Clock::now() - last_heard_ > std::chrono::milliseconds(options_.learner_timeout_ms);
  }

  // Handles a message that ends the session (shutdown, refusal); true if it did.
  bool Ends(const LearnerEnvelope& envelope, Outcome& outcome) {
    if (envelope.has_shutdown()) {
      SayGoodbye(session_, "shutdown received");
      report_.reason = "learner: " + envelope.shutdown().reason();
      spdlog::info("learner says stop ({}); exiting", envelope.shutdown().reason());
      outcome = Outcome::kFinished;
      return true;
    }
    if (envelope.has_refusal()) {
      if (envelope.refusal().rejoin()) {
        spdlog::info("learner asks to rejoin ({})", envelope.refusal().reason());
        outcome = Outcome::kRejoin;
      } else {
        report_.exit_code = 2;
        report_.reason = "refused by the learner: " + envelope.refusal().reason();
        spdlog::error("{}", report_.reason);
        outcome = Outcome::kFinished;
      }
      return true;
    }
    return false;
  }

  // One membership: join, then serve grants until it ends.
  Outcome Session(int& backoff) {
    session_ = 0;
    // Join: Hello until an Assignment comes back.
    std::optional<Assignment> assignment;
    while (!assignment) {
      if (Stopped(options_)) return Outcome::kFinished;
      if (SilentTooLong()) return Outcome::kRebuild;
      WorkerEnvelope hello;
      hello.mutable_hello()->set_worker_name(options_.name);
      hello.mutable_hello()->set_incarnation(incarnation_);
      hello.mutable_hello()->set_num_envs(options_.num_envs);
      bool sent = false;
      const auto deadline = Clock::now() + std::chrono::milliseconds(backoff);
      while (!assignment && Clock::now() < deadline && !Stopped(options_)) {
        // Until the connection is up a send fails at once (ZMQ_IMMEDIATE): try again shortly.
        if (!sent) sent = SendEnvelope(hello);
        auto envelope = Receive(50);
        if (!envelope) continue;
        Outcome outcome;
        if (Ends(*envelope, outcome)) {
          if (outcome == Outcome::kFinished) return outcome;
          continue;  // a refusal of an older session: our Hello is on its way
        }
        if (envelope->has_assignment()) assignment = envelope->assignment();
      }
      backoff = std::min(backoff * 2, options_.max_backoff_ms);
    }
    backoff = options_.join_retry_ms;

    std::optional<EnvSpec> spec;
    std::shared_ptr<const ActorNetwork> actor;
    try {
      spec = MakeEnvSpec(assignment->config().env(), "assignment");
      const PpoConfig ppo = ValidatedPpoConfig(assignment->config().ppo(), "assignment");
      actor = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(assignment->weights()));
      CheckActorFitsSpec(*actor, *spec);
      num_envs_ = options_.num_envs > 0 ? options_.num_envs : ppo.rollout_envs();
      reward_shaping_ = ppo.reward_shaping();
    } catch (const std::exception& e) {
      ++report_.bad_messages;
      spdlog::error("the learner's assignment is unusable ({}); joining again later", e.what());
      Sleep(backoff);
      return Outcome::kRejoin;
    }
    const uint64_t session = assignment->session();
    session_ = session;
    const int heartbeat_ms = std::clamp(assignment->heartbeat_ms(), 10, 60'000);
    ++report_.joins;
    spdlog::info("joined {} as session {:016x}: {} envs, policy v{}", options_.learner, session, num_envs_,
                 actor->policy_version());
    RolloutCollector collector(WithObservationModel(*spec), num_envs_, assignment->stream_seed(), 0, reward_shaping_);
    uint64_t sequence = 0;
    // While idle, a heartbeat every heartbeat_ms whatever else arrives (a KeepAlive stream from
    // a busy learner must not silence it: the learner reads the heartbeats when it is back).
    Clock::time_point next_heartbeat = Clock::now() + std::chrono::milliseconds(heartbeat_ms);
    while (!Stopped(options_)) {
      const auto wait = std::chrono::duration_cast<std::chrono::milliseconds>(next_heartbeat - Clock::now());
      auto envelope = Receive(static_cast<int>(std::max<int64_t>(0, wait.count())));
      if (Clock::now() >= next_heartbeat) {
        if (SilentTooLong()) return Outcome::kRebuild;
        WorkerEnvelope heartbeat;
        heartbeat.set_session(session);
        heartbeat.mutable_heartbeat()->set_policy_version(actor->policy_version());
        SendEnvelope(heartbeat);
        next_heartbeat = Clock::now() + std::chrono::milliseconds(heartbeat_ms);
      }
      if (!envelope) continue;
      Outcome outcome;
      if (Ends(*envelope, outcome)) return outcome;
      if (!envelope->has_grant()) continue;  // e.g. a KeepAlive: Receive noted that the learner is there
      const Grant& grant = envelope->grant();
      if (grant.has_weights()) {
        try {
          auto next = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(grant.weights()));
          CheckActorFitsSpec(*next, *spec);
          actor = std::move(next);
        } catch (const std::exception& e) {
          ++report_.bad_messages;
          spdlog::warn("ignored weights from the learner: {}", e.what());
          continue;
        }
      }
      if (actor->policy_version() != grant.policy_version()) continue;  // our heartbeat asks for the weights
      const int64_t min_steps = std::clamp<int64_t>(grant.min_steps(), 1, kMaxBatchSteps / 2);
      const auto start = Clock::now();
      const TrajectoryBatch batch = collector.Collect(actor, min_steps);
      WorkerEnvelope message;
      message.set_session(session);
      *message.mutable_trajectories() = ToWire(batch, ++sequence);
      message.mutable_trajectories()->set_collect_seconds(std::chrono::duration<double>(Clock::now() - start).count());
      if (SendEnvelope(message)) {
        ++report_.batches_sent;
        report_.steps_sent += static_cast<uint64_t>(batch.steps());
      }
      // The learner's silence counts from here: while collecting, this worker was not listening.
      last_heard_ = Clock::now();
      next_heartbeat = last_heard_ + std::chrono::milliseconds(heartbeat_ms);
    }
    SayGoodbye(session, "stopped by signal");
    return Outcome::kFinished;
  }

  WorkerOptions options_;
  uint64_t session_ = 0;  // the current session (0: none), for Goodbye
  zmq::context_t context_{1};
  std::unique_ptr<zmq::socket_t> socket_;
  uint64_t incarnation_ = 0;
  int num_envs_ = 64;
  double reward_shaping_ = 0;
  Clock::time_point last_heard_ = Clock::now();
  WorkerReport report_;
};

}  // namespace

WorkerReport RunWorker(const WorkerOptions& options) {
  Worker worker(options);
  WorkerReport report = worker.Run();
  if (options.stop && options.stop->load() && report.reason.empty()) report.reason = "stopped by signal";
  return report;
}

}  // namespace marla
