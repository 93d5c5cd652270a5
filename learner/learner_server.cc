// The learner's socket loop (learner/learner_server.h). Over 400 lines because the message
// handlers (ReceiveOne, Handle, Join, Ingest) are one chain of checks that is read, and
// audited, as a whole; every part with state of its own lives in its own header.
#include "learner/learner_server.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <memory>
#include <optional>
#include <random>
#include <vector>
#include <zmq.hpp>

#include "batch_check/batch_verifier.h"
#include "env/config.h"
#include "env/rng.h"
#include "learner/ingest_report.h"
#include "learner/learner_socket.h"
#include "learner/peer_ledger.h"
#include "learner/rejection_log.h"
#include "learner/session_table.h"
#include "learner/training_driver.h"
#include "policies/actor.h"
#include "wire/wire.h"

namespace marla {
namespace {

using Clock = std::chrono::steady_clock;

// Hello, Heartbeat and Goodbye are far smaller; anything larger must be an answer to a grant.
constexpr size_t kSmallFrameBytes = 64 << 10;
// Well inside a worker's learner_timeout_ms (10 s by default, 500 ms at least).
constexpr std::chrono::milliseconds kKeepAliveInterval{250};

uint64_t RandomSeed() {
  std::random_device device;
  return (static_cast<uint64_t>(device()) << 32) ^ device();
}

// The socket loop: transport, message checks and the wiring between the SessionTable (who may
// send what), the TrainingDriver (what is trained) and the ingest report.
class Learner {
 public:
  Learner(const ExperimentConfig& config, const LearnerOptions& options)
      : options_(options),
        driver_(config, {options.run_dir,
                         options.resume,
                         options.total_steps,
                         "learner",
                         {},
                         [this] { KeepWorkersAlive(); },
                         options.ranks}),
        spec_(driver_.spec()),
        ppo_(driver_.ppo()),
        runtime_(driver_.runtime()),
        sessions_(runtime_, ppo_.batch_steps(), ppo_.rollout_envs(),
                  static_cast<int64_t>(spec_.num_agents) * (spec_.horizon + 1), RandomSeed()),
        verifier_(spec_, ppo_, runtime_, sessions_.MaxLag(), options.verify_behaviour),
        incarnation_(RandomSeed()),
        peers_(static_cast<double>(runtime_.peer_rejects_per_s())),
        socket_(options.bind, options.curve_secret, options.allowed_keys, options.insecure_bind_all) {
    PublishWeights();
  }

  LearnerReport Run() {
    const std::string endpoint = socket_.Bind();
    spdlog::info("learner listening on {} ({} mode, batch {} agent-steps, budget {})", endpoint,
                 runtime_.mode() == RuntimeConfig::SYNC ? "sync" : "async", ppo_.batch_steps(), driver_.total_steps());
    if (options_.curve_secret.empty() && !IsLocalEndpoint(endpoint)) {
      spdlog::warn(
          "listening on {} WITHOUT AUTHENTICATION: anyone who can reach this port can read the weights "
          "and inject trajectories. Use it only on a trusted network.",
          endpoint);
    }
    if (options_.on_bound) options_.on_bound(endpoint);
    driver_.StartClock();
    LearnerReport report;
    while (!driver_.done()) {
      if (options_.stop && options_.stop->load()) {
        report.stopped_early = true;
        break;
      }
      try {
        socket_.Poll(50);
        // Drain what is queued, but for at most 50 ms, so timeouts, counters and updates keep
        // their pace under any load.
        const auto until = Clock::now() + std::chrono::milliseconds(50);
        while (Clock::now() < until && ReceiveOne()) {
        }
        DrainMonitor();
        DropSilentSessions();
        if (Clock::now() - last_ingest_write_ > std::chrono::seconds(1)) WriteIngest();  // counters stay fresh
        if (driver_.MetricsFileDue()) WriteMetricsFile(false);  // metrics.prom: every few seconds
        if (!options_.ingest_only) MaybeUpdate();               // ingest-only still grants: batches answer grants
        GrantWork();
      } catch (const zmq::error_t& e) {
        // A signal (SIGTERM) interrupted a send or receive: the loop looks at the stop flag. A
        // message it cut short is one the peer's timeouts already cover.
        if (e.num() != EINTR) throw;
      }
    }
    const auto final_checkpoint = driver_.SaveFinal(std::nullopt);
    ShutDownWorkers(report.stopped_early ? "learner stopped" : "training finished");
    WriteIngest();
    WriteMetricsFile(true);
    report.agent_steps = driver_.agent_steps();
    report.episodes = driver_.episodes();
    report.updates = driver_.updates();
    report.wall_seconds = driver_.wall_seconds();
    report.final_checkpoint = final_checkpoint;
    SyncSocketCounters();
    report.ingest = counters_;
    socket_.Close();
    return report;
  }

 private:
  void DrainMonitor() {
    for (const HandshakeFailure& f : socket_.DrainHandshakeFailures()) {
      ++counters_.rejected[f.refused_key ? "handshake_refused_key" : "handshake_failed"];
      warnings_.Warn("handshake", "peer " + f.address,
                     f.refused_key ? "its key is not on the allow-list"
                                   : "the CURVE/ZMTP handshake failed (plaintext client or wrong server key?)");
    }
  }

  // Tells every worker to stop and waits (bounded) for their Goodbyes: a worker reads its
  // inbound queue only between collections, and with ZMQ_IMMEDIATE a closed connection drops
  // what it has not read yet, so the learner must stay until the message was seen.
  void ShutDownWorkers(const std::string& reason) {
    shutting_down_ = reason;
    for (const auto& [id, session] : sessions_.sessions()) SendShutdown(session.routing_id);
    const auto deadline = Clock::now() + std::chrono::seconds(3);
    while (!sessions_.empty() && Clock::now() < deadline) {
      socket_.Poll(20);
      for (int i = 0; i < 10000 && ReceiveOne(); ++i) {
      }
    }
    if (!sessions_.empty()) spdlog::warn("{} workers did not confirm the shutdown", sessions_.size());
  }

  void SendShutdown(const std::string& routing_id) {
    LearnerEnvelope envelope;
    envelope.mutable_shutdown()->set_reason(shutting_down_);
    socket_.Send(routing_id, envelope);
  }

  // Receives and handles one message; false when none is waiting.
  bool ReceiveOne() {
    std::optional<ReceivedMessage> message = socket_.Receive();
    if (!message) return false;
    const std::string& routing_id = message->routing_id;
    received_bytes_ += message->bytes;  // marla_received_bytes_total
    bool is_new = false;
    const bool admitted = peers_.Admit(routing_id, message->bytes, Clock::now(), &is_new);
    if (is_new && !message->frames.empty()) {
      try {
        peers_.SetAddress(routing_id, message->frames[0].gets("Peer-Address"));
      } catch (const zmq::error_t&) {  // not a TCP peer
      }
    }
    if (!admitted) {  // quarantined: over its rejection budget, dropped unread
      ++counters_.rejected["rate_limited"];
      return true;
    }
    if (message->frames.size() != 1) {
      Reject("framing", routing_id, std::to_string(message->frames.size()) + " body frames, want 1");
      return true;
    }
    Handle(routing_id, message->frames[0]);
    return true;
  }

  std::string Describe(const std::string& routing_id) const {
    if (const Session* s = sessions_.FindByRouting(routing_id)) return "worker " + s->name + " (" + s->peer + ")";
    return "peer " + Hex(routing_id);
  }

  void Reject(const std::string& reason, const std::string& routing_id, const std::string& detail) {
    ++counters_.rejected[reason];
    peers_.CountRejected(routing_id);
    warnings_.Warn(reason, Describe(routing_id), detail);
  }

  void Refuse(const std::string& routing_id, const std::string& reason, bool rejoin) {
    LearnerEnvelope envelope;
    envelope.mutable_refusal()->set_reason(reason);
    envelope.mutable_refusal()->set_rejoin(rejoin);
    socket_.Send(routing_id, envelope);
  }

  // Frames above kSmallFrameBytes are trajectories: refused before they are parsed unless their
  // session holds a grant they fit, so a worker cannot make the learner decode more than it asked for.
  bool AdmitFrameSize(const std::string& routing_id, const zmq::message_t& frame) {
    if (frame.size() <= kSmallFrameBytes) return true;
    const std::optional<uint64_t> id = PeekSession(frame.data(), frame.size());
    Session* session = id ? sessions_.Find(*id) : nullptr;
    if (session == nullptr || session->granted == 0) {
      Reject("no_grant", routing_id, std::to_string(frame.size()) + " bytes from a session that holds no grant");
      return false;
    }
    const int64_t limit = MaxTrajectoryFrameBytes(spec_, sessions_.MaxSteps(*session));
    if (static_cast<int64_t>(frame.size()) <= limit) return true;
    Reject("oversized", routing_id,
           std::to_string(frame.size()) + " bytes, more than the " + std::to_string(limit) + " its grant allows");
    sessions_.EndGrant(*session);  // it answered; the grant goes to whoever asks next
    return false;
  }

  void Handle(const std::string& routing_id, zmq::message_t& frame) {
    if (!AdmitFrameSize(routing_id, frame)) return;
    WorkerEnvelope envelope;
    if (frame.size() == 0 || !envelope.ParseFromArray(frame.data(), static_cast<int>(frame.size()))) {
      Reject("parse", routing_id, std::to_string(frame.size()) + " bytes that are not a WorkerEnvelope");
      return;
    }
    if (envelope.protocol_version() != kProtocolVersion) {
      Reject("protocol_version", routing_id,
             "protocol_version " + std::to_string(envelope.protocol_version()) + ", this learner speaks " +
                 std::to_string(kProtocolVersion));
      Refuse(routing_id, "protocol version " + std::to_string(kProtocolVersion) + " required", false);
      return;
    }
    if (envelope.has_hello()) {
      if (!shutting_down_.empty()) {
        SendShutdown(routing_id);
        return;
      }
      Join(routing_id, envelope.hello(), frame);
      return;
    }
    if (envelope.body_case() == WorkerEnvelope::BODY_NOT_SET) {
      Reject("parse", routing_id, "envelope without a body");
      return;
    }
    Session* session = envelope.session() == 0 ? nullptr : sessions_.Find(envelope.session());
    if (session == nullptr) {  // e.g. a session of this learner's predecessor
      Reject("unknown_session", routing_id, "session " + std::to_string(envelope.session()) + " is not known");
      Refuse(routing_id, "unknown session: join again", true);
      return;
    }
    sessions_.Touch(*session, routing_id, Clock::now());
    if (envelope.has_goodbye()) {
      spdlog::info("worker {} left ({})", session->name, SafeName(envelope.goodbye().reason()));
      sessions_.Depart(session->id);
      return;
    }
    if (!shutting_down_.empty()) {
      SendShutdown(routing_id);
      return;
    }
    if (envelope.has_heartbeat()) {
      sessions_.Heartbeat(*session, envelope.heartbeat().policy_version(), Clock::now());
      return;
    }
    Ingest(*session, envelope.trajectories());
  }

  void Join(const std::string& routing_id, const Hello& hello, zmq::message_t& frame) {
    if (sessions_.size() >= SessionTable::kMaxSessions) {
      Reject("too_many_workers", routing_id, std::to_string(SessionTable::kMaxSessions) + " sessions are open");
      return;
    }
    if (hello.num_envs() < 0 || hello.num_envs() > 65536) {
      Reject("invalid_hello", routing_id, "num_envs " + std::to_string(hello.num_envs()) + " outside [0, 65536]");
      Refuse(routing_id, "num_envs must be in [0, 65536]", false);
      return;
    }
    std::string peer = "?";
    try {
      peer = frame.gets("Peer-Address");
    } catch (const zmq::error_t&) {
      // No peer address on this transport: the session is named "?".
    }
    // A worker repeats its Hello until an Assignment reaches it, and a learner busy at start-up
    // (fitting the peer-evidence increments, a warm start) reads several at once. A Hello on the
    // connection of an open session, from the same worker process (name and incarnation), is such
    // a repeat: it is answered with that session's Assignment again. Opening a second session
    // would leave the worker serving the first while the learner grants to the second, and
    // refuse its first batch.
    if (const Session* open = sessions_.FindByRouting(routing_id);
        open != nullptr && open->name == SafeName(hello.worker_name()) && open->incarnation == hello.incarnation()) {
      ++counters_.repeated_hellos;
      SendAssignment(routing_id, *open);
      return;
    }
    Session session = sessions_.Open(routing_id, SafeName(hello.worker_name()), peer, hello.incarnation(),
                                     hello.num_envs(), driver_.policy_version(), Clock::now());
    session.stream_seed = DeriveSeed(driver_.config().seed() ^ incarnation_, 0x3000 + counters_.sessions_joined);
    if (!SendAssignment(routing_id, session)) return;
    ++counters_.sessions_joined;
    spdlog::info("worker {} joined from {} (session {:016x}, policy v{}, {} workers)", session.name, session.peer,
                 session.id, session.joined_version, sessions_.size() + 1);
    sessions_.Insert(std::move(session));
  }

  // The Assignment of `session`: its id and stream seed, the config, the current weights.
  bool SendAssignment(const std::string& routing_id, const Session& session) {
    LearnerEnvelope envelope;
    Assignment* assignment = envelope.mutable_assignment();
    assignment->set_session(session.id);
    *assignment->mutable_config() = driver_.config();
    assignment->set_stream_seed(session.stream_seed);
    *assignment->mutable_weights() = weights_;
    assignment->set_heartbeat_ms(runtime_.heartbeat_ms());
    return socket_.Send(routing_id, envelope);
  }

  void Ingest(Session& session, const TrajectoryData& data) {
    int64_t max_steps = 0;
    switch (sessions_.AdmitBatch(session, data.sequence(), &max_steps)) {
      case BatchAdmission::kDuplicate:
        Reject("duplicate", session.routing_id,
               "sequence " + std::to_string(data.sequence()) + " after " + std::to_string(session.last_sequence));
        return;
      case BatchAdmission::kNoGrant:
        Reject("no_grant", session.routing_id, "a batch from a session that holds no grant");
        return;
      case BatchAdmission::kAccepted:
        break;
    }
    BatchRefusal refusal;
    switch (verifier_.Check(data, driver_.policy_version(), max_steps, &refusal)) {
      case BatchVerifier::Verdict::kRefused:
        Reject(refusal.reason, session.routing_id, refusal.detail);
        return;
      case BatchVerifier::Verdict::kStale:
        ++counters_.stale_batches;
        counters_.stale_steps += data.action_size();
        return;
      case BatchVerifier::Verdict::kAccepted:
        break;
    }
    ++counters_.accepted_batches;
    counters_.accepted_steps += data.action_size();
    ++session.accepted_batches;
    session.accepted_steps += data.action_size();
    if (options_.ingest_only) {
      counters_.decoded_steps += static_cast<uint64_t>(FromWire(data).steps());  // decoded, then dropped
      return;
    }
    pending_steps_ += data.action_size();
    pending_.push_back(FromWire(data));
  }

  // The weights workers get from now on, and the actors whose data can still be checked.
  void PublishWeights() {
    weights_ = driver_.ExportActor();
    verifier_.Publish(driver_.policy_version(), weights_);
  }

  // While a validation runs (TrainingDriverOptions::while_validating) the learner reads
  // nothing, and a worker that hears nothing for its learner_timeout_ms rebuilds its socket and
  // joins again, losing its session. So every kKeepAliveInterval it tells each worker it is alive.
  void KeepWorkersAlive() {
    const auto now = Clock::now();
    if (now - last_keep_alive_ < kKeepAliveInterval) return;
    last_keep_alive_ = now;
    LearnerEnvelope envelope;
    envelope.mutable_keep_alive();
    for (const auto& [id, session] : sessions_.sessions()) socket_.Send(session.routing_id, envelope);
  }

  void DropSilentSessions() {
    for (const Session& s : sessions_.DropSilent(Clock::now())) {
      spdlog::warn("worker {} ({}) silent for over {} ms: dropped", s.name, s.peer, runtime_.worker_timeout_ms());
      ++counters_.sessions_timed_out;
    }
  }

  void GrantWork() {
    const uint64_t version = driver_.policy_version();
    sessions_.Grant(version, pending_steps_, Clock::now(), [&](const Session& s, int64_t steps, bool with_weights) {
      LearnerEnvelope envelope;
      Grant* grant = envelope.mutable_grant();
      grant->set_policy_version(version);
      grant->set_min_steps(steps);
      if (with_weights) *grant->mutable_weights() = weights_;
      return socket_.Send(s.routing_id, envelope);
    });
  }

  void MaybeUpdate() {
    if (pending_steps_ < ppo_.batch_steps()) return;
    const uint64_t version = driver_.policy_version();
    const auto now = Clock::now();
    if (!batch_complete_) batch_complete_ = now;
    if (sessions_.AwaitsGrant(version, *batch_complete_, now)) return;  // SYNC: a late batch belongs in it
    batch_complete_.reset();
    TrajectoryBatch batch;
    double lag_sum = 0;
    BatchOrigin origin;
    for (const auto& part : pending_) {
      const uint64_t lag = version - part.policy_version;
      lag_sum += static_cast<double>(lag) * part.steps();
      origin.policy_lag_max = std::max(origin.policy_lag_max, lag);
      batch.Append(part);
    }
    pending_.clear();
    pending_steps_ = 0;
    origin.policy_lag_mean = lag_sum / static_cast<double>(batch.steps());
    origin.workers = static_cast<int>(sessions_.size());
    if (!driver_.Train(batch, origin)) return;
    PublishWeights();
    counters_.trained_steps += batch.steps();
    WriteIngest();
    if (options_.on_update) options_.on_update(driver_.Progress(static_cast<int>(sessions_.size())));
  }

  // The driver's and the socket's counters are part of ingest.json and metrics.prom.
  void SyncSocketCounters() {
    counters_.send_failures = socket_.send_failures();
    counters_.zap_admitted = socket_.zap_admitted();
    counters_.zap_refused = socket_.zap_refused();
  }
  void SyncDriverCounters() {
    counters_.dropped_updates = driver_.counters().dropped_updates;
    counters_.dropped_update_steps = driver_.counters().dropped_update_steps;
    counters_.checkpoint_failures = driver_.counters().checkpoint_failures;
  }

  void WriteIngest() {
    last_ingest_write_ = Clock::now();
    SyncDriverCounters();
    SyncSocketCounters();
    IngestReport report;
    report.wall_seconds = driver_.wall_seconds();
    report.policy_version = driver_.policy_version();
    report.agent_steps = driver_.agent_steps();
    report.updates = driver_.updates();
    report.pending_steps = pending_steps_;
    report.metrics_write_failures = driver_.metrics_write_failures();
    report.curve = socket_.curve();
    report.counters = &counters_;
    report.peers = &peers_;
    report.sessions = &sessions_;
    WriteIngestReport(options_.run_dir, report);
  }

  // metrics.prom (learner/run_metrics.h): the driver's figures plus the counters of ingest.json.
  void WriteMetricsFile(bool finished) {
    SyncDriverCounters();
    SyncSocketCounters();
    RunMetricsSnapshot snapshot = driver_.MetricsSnapshot(finished, static_cast<int>(sessions_.size()));
    snapshot.ingest = &counters_;
    snapshot.received_bytes = received_bytes_;
    snapshot.pending_steps = pending_steps_;
    snapshot.peers_tracked = peers_.size();
    driver_.WriteMetricsFile(snapshot);
  }

  LearnerOptions options_;
  TrainingDriver driver_;
  const EnvSpec& spec_;
  const PpoConfig& ppo_;
  const RuntimeConfig& runtime_;
  SessionTable sessions_;
  BatchVerifier verifier_;
  uint64_t incarnation_;
  IngestCounters counters_;
  PeerLedger peers_;
  WarningLimiter warnings_;
  LearnerSocket socket_;
  ActorWeights weights_;
  std::vector<TrajectoryBatch> pending_;
  int64_t pending_steps_ = 0;
  std::optional<Clock::time_point> batch_complete_;  // when pending_steps_ reached batch_steps
  std::string shutting_down_;                        // non-empty once the run is over: every message gets a Shutdown
  Clock::time_point last_ingest_write_ = Clock::now();
  Clock::time_point last_keep_alive_;
  uint64_t received_bytes_ = 0;
};

}  // namespace

LearnerReport RunLearner(const ExperimentConfig& config, const LearnerOptions& options) {
  Learner learner(config, options);
  return learner.Run();
}

}  // namespace marla
