#include "learner/learner_server.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstring>
#include <deque>
#include <filesystem>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <unordered_map>
#include <vector>
#include <zmq.hpp>

#include "common/actor.h"
#include "common/checkpoint_file.h"
#include "common/config.h"
#include "common/curve.h"
#include "common/rng.h"
#include "common/wire.h"
#include "learner/peer_ledger.h"
#include "learner/ppo_learner.h"
#include "learner/ppo_math.h"
#include "learner/run_directory.h"
#include "learner/run_metrics.h"
#include "learner/validation.h"

namespace marla {
namespace {

using Clock = std::chrono::steady_clock;

// Hello, Heartbeat and Goodbye are far smaller; anything larger must be an answer to a grant.
constexpr size_t kSmallFrameBytes = 64 << 10;

double Millis(Clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); }

std::string Hex(const std::string& bytes) {
  static const char* digits = "0123456789abcdef";
  std::string out;
  for (unsigned char c : bytes) {
    out += digits[c >> 4];
    out += digits[c & 15];
  }
  return out;
}

// Worker names come off the network: keep them printable and short before they reach a log.
std::string SafeName(const std::string& name) {
  std::string out;
  for (char c : name) {
    if (out.size() >= 64) break;
    out += (std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.' || c == ':' || c == ' ')
               ? c
               : '?';
  }
  return out.empty() ? "unnamed" : out;
}

// At most one warning per (reason, sender) every few seconds, with the count of the rest.
class WarningLimiter {
 public:
  void Warn(const std::string& reason, const std::string& sender, const std::string& detail) {
    auto& entry = entries_[reason + "|" + sender];
    const auto now = Clock::now();
    if (entry.printed && now - entry.last < std::chrono::seconds(5)) {
      ++entry.suppressed;
      return;
    }
    if (entries_.size() > 10000) entries_.clear();  // bounded even under a flood of senders
    spdlog::warn("rejected message from {} ({}): {}{}", sender, reason, detail,
                 entry.suppressed ? " (+" + std::to_string(entry.suppressed) + " similar suppressed)" : "");
    entry = {now, 0, true};
  }

 private:
  struct Entry {
    Clock::time_point last;
    uint64_t suppressed = 0;
    bool printed = false;
  };
  std::unordered_map<std::string, Entry> entries_;
};

struct Session {
  uint64_t id = 0;
  std::string routing_id, name, peer;
  uint64_t incarnation = 0;
  Clock::time_point joined, last_seen, grant_time;
  uint64_t last_sequence = 0;
  int64_t granted = 0;  // outstanding agent-steps of the current grant (0: none)
  uint64_t grant_version = 0;
  uint64_t weights_version = 0;  // the newest weights this worker was sent
  bool wants_grant = true;
  uint64_t accepted_batches = 0, accepted_steps = 0, joined_version = 0;
  int num_envs = 0;  // episodes the worker steps together (its Hello, or ppo.rollout_envs)

  nlohmann::json ToJson(bool alive) const {
    char id_hex[20];
    std::snprintf(id_hex, sizeof id_hex, "%016llx", static_cast<unsigned long long>(id));
    return {{"session", id_hex},
            {"name", name},
            {"incarnation", incarnation},
            {"peer", peer},
            {"alive", alive},
            {"accepted_batches", accepted_batches},
            {"accepted_steps", accepted_steps},
            {"joined_version", joined_version}};
  }
};

class Learner {
 public:
  Learner(const ExperimentConfig& config_in, const LearnerOptions& options)
      : config_(config_in),
        options_(options),
        spec_(MakeEnvSpec(config_.env(), "config")),
        ppo_((*config_.mutable_ppo() =
                  WithStepBudget(ValidatedPpoConfig(config_.ppo(), "config"), options.total_steps))),
        runtime_((*config_.mutable_runtime() = ValidatedRuntimeConfig(config_.runtime(), "config"))),
        learner_(spec_, ppo_, config_.seed()),
        socket_(context_, zmq::socket_type::router) {
    std::random_device device;
    incarnation_ = (static_cast<uint64_t>(device()) << 32) ^ device();
    if (options_.resume) {
      std::string path, skipped;
      const Checkpoint checkpoint = ReadLatestCheckpoint(options_.run_dir, &path, &skipped);
      if (!skipped.empty()) spdlog::warn("skipped unreadable checkpoints: {}", skipped);
      learner_.LoadState(checkpoint);
      agent_steps_ = checkpoint.agent_steps();
      episodes_ = checkpoint.episodes();
      updates_ = checkpoint.updates();
      wall_offset_ = checkpoint.wall_seconds();
      resumed_best_risk_ = ResumedBestRisk(checkpoint, config_);
      spdlog::info("resumed from {}: {} agent-steps, {} updates, policy v{}", path, agent_steps_, updates_,
                   learner_.policy_version());
    } else {
      const auto warm_start = Clock::now();
      if (auto imitation = WarmStart(learner_, spec_, ppo_, config_.seed())) {
        spdlog::info("warm start: imitated {} in {:.1f} s (cross-entropy {:.3f} -> {:.3f}, {:.1f}% of actions matched)",
                     imitation->teacher, std::chrono::duration<double>(Clock::now() - warm_start).count(),
                     imitation->first_epoch_loss, imitation->last_epoch_loss, 100 * imitation->accuracy);
      }
    }
    run_dir_.emplace(options_.run_dir, options_.resume, config_, updates_);
    best_checkpoint_.emplace(spec_, runtime_, config_.seed(), resumed_best_risk_);
    total_ = ppo_.total_agent_steps();
    PublishWeights();
  }

  LearnerReport Run() {
    ConfigureSocket(socket_, 10000, 10000);
    socket_.set(zmq::sockopt::router_mandatory, 1);
    const bool curve = !options_.curve_secret.empty();
    if (curve) {
      // The ZAP handler lives in this socket's context and domain enforcement is on, so the
      // learner fails closed; both must be in place before bind.
      zap_ = std::make_unique<ZapHandler>(context_, options_.allowed_keys);
      MakeCurveServer(socket_, options_.curve_secret);
    } else if (!IsLocalEndpoint(options_.bind) && !options_.insecure_bind_all) {
      throw ConfigError("refusing to listen on " + options_.bind +
                        " without CURVE keys: give --curve-secret and --allow (see marla keygen), bind "
                        "tcp://127.0.0.1:PORT, or pass --insecure-bind-all on a trusted network");
    }
    // Handshake failures (a plaintext client, a wrong server key, a refused key) are counted.
    zmq_socket_monitor(
        socket_.handle(), "inproc://marla-learner-monitor",
        ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL | ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL | ZMQ_EVENT_HANDSHAKE_FAILED_AUTH);
    monitor_.set(zmq::sockopt::linger, 0);
    monitor_.connect("inproc://marla-learner-monitor");
    try {
      socket_.bind(options_.bind);
    } catch (const zmq::error_t& e) {
      throw ListenError("cannot listen on " + options_.bind + ": " + e.what());
    }
    const std::string endpoint = socket_.get(zmq::sockopt::last_endpoint);
    spdlog::info("learner listening on {} ({} mode, batch {} agent-steps, budget {})", endpoint,
                 runtime_.mode() == RuntimeConfig::SYNC ? "sync" : "async", ppo_.batch_steps(), total_);
    if (!curve && !IsLocalEndpoint(endpoint)) {
      spdlog::warn(
          "listening on {} WITHOUT AUTHENTICATION: anyone who can reach this port can read the weights "
          "and inject trajectories. Use it only on a trusted network.",
          endpoint);
    }
    if (options_.on_bound) options_.on_bound(endpoint);
    start_ = Clock::now();
    steps_at_start_ = agent_steps_;
    LearnerReport report;
    while (agent_steps_ < total_) {
      if (options_.stop && options_.stop->load()) {
        report.stopped_early = true;
        break;
      }
      try {
        zmq::pollitem_t item{socket_.handle(), 0, ZMQ_POLLIN, 0};
        Poll(item, 50);
        // Drain what is queued, but for at most 50 ms, so timeouts, counters and updates keep
        // their pace under any load.
        const auto until = Clock::now() + std::chrono::milliseconds(50);
        while (Clock::now() < until && ReceiveOne()) {
        }
        DrainMonitor();
        DropSilentSessions();
        if (Clock::now() - last_ingest_write_ > std::chrono::seconds(1)) WriteIngest();  // counters stay fresh
        if (metrics_file_.Due()) WriteMetricsFile(false);  // metrics.prom: every few seconds
        if (!options_.ingest_only) MaybeUpdate();          // ingest-only still grants: batches answer grants
        GrantWork();
      } catch (const zmq::error_t& e) {
        // A signal (SIGTERM) interrupted a send or receive: the loop looks at the stop flag. A
        // message it cut short is one the peer's timeouts already cover.
        if (e.num() != EINTR) throw;
      }
    }
    const auto final_checkpoint = run_dir_->SaveFinal(Snapshot());
    ShutDownWorkers(report.stopped_early ? "learner stopped" : "training finished");
    WriteIngest();
    WriteMetricsFile(true);
    report.agent_steps = agent_steps_;
    report.episodes = episodes_;
    report.updates = updates_;
    report.wall_seconds = Wall();
    report.final_checkpoint = final_checkpoint;
    report.ingest = counters_;
    zmq_socket_monitor(socket_.handle(), nullptr, 0);
    monitor_.close();
    socket_.close();  // linger is bounded (ConfigureSocket), so this never hangs on a dead worker
    return report;
  }

 private:
  double Wall() const { return wall_offset_ + std::chrono::duration<double>(Clock::now() - start_).count(); }

  static bool IsLocalEndpoint(const std::string& endpoint) {
    return endpoint.rfind("tcp://127.", 0) == 0 || endpoint.rfind("tcp://localhost:", 0) == 0 ||
           endpoint.rfind("ipc://", 0) == 0 || endpoint.rfind("inproc://", 0) == 0;
  }

  void DrainMonitor() {
    for (int i = 0; i < 1000; ++i) {
      zmq::message_t event, address;
      if (!monitor_.recv(event, zmq::recv_flags::dontwait)) break;
      if (monitor_.get(zmq::sockopt::rcvmore)) (void)monitor_.recv(address, zmq::recv_flags::dontwait);
      uint16_t id = 0;
      if (event.size() >= sizeof id) std::memcpy(&id, event.data(), sizeof id);
      ++counters_.rejected[id == ZMQ_EVENT_HANDSHAKE_FAILED_AUTH ? "handshake_refused_key" : "handshake_failed"];
      warnings_.Warn("handshake", "peer " + address.to_string(),
                     id == ZMQ_EVENT_HANDSHAKE_FAILED_AUTH
                         ? "its key is not on the allow-list"
                         : "the CURVE/ZMTP handshake failed (plaintext client or wrong server key?)");
    }
    if (zap_) {
      counters_.zap_admitted = zap_->admitted();
      counters_.zap_refused = zap_->refused();
    }
  }

  // Tells every worker to stop and waits (bounded) for their Goodbyes: a worker reads its
  // inbound queue only between collections, and with ZMQ_IMMEDIATE a closed connection drops
  // what it has not read yet, so the learner must stay until the message was seen.
  void ShutDownWorkers(const std::string& reason) {
    shutting_down_ = reason;
    for (auto& [id, session] : sessions_) SendShutdown(session.routing_id);
    const auto deadline = Clock::now() + std::chrono::seconds(3);
    while (!sessions_.empty() && Clock::now() < deadline) {
      zmq::pollitem_t item{socket_.handle(), 0, ZMQ_POLLIN, 0};
      Poll(item, 20);
      for (int i = 0; i < 10000 && ReceiveOne(); ++i) {
      }
    }
    if (!sessions_.empty()) spdlog::warn("{} workers did not confirm the shutdown", sessions_.size());
  }

  void SendShutdown(const std::string& routing_id) {
    LearnerEnvelope envelope;
    envelope.mutable_shutdown()->set_reason(shutting_down_);
    Send(routing_id, envelope);
  }

  static void Poll(zmq::pollitem_t& item, int ms) {
    try {
      zmq::poll(&item, 1, std::chrono::milliseconds(ms));
    } catch (const zmq::error_t& e) {
      if (e.num() != EINTR) throw;  // a signal: the loop looks at the stop flag
    }
  }

  // Receives and handles one message; false when none is waiting.
  bool ReceiveOne() {
    zmq::message_t routing;
    if (!socket_.recv(routing, zmq::recv_flags::dontwait)) return false;
    std::vector<zmq::message_t> frames;
    while (socket_.get(zmq::sockopt::rcvmore)) {
      frames.emplace_back();
      if (!socket_.recv(frames.back(), zmq::recv_flags::dontwait)) break;
    }
    const std::string routing_id = routing.to_string();
    size_t bytes = 0;
    for (const auto& f : frames) bytes += f.size();
    received_bytes_ += bytes;  // marla_received_bytes_total
    bool is_new = false;
    const bool admitted = peers_.Admit(routing_id, bytes, Clock::now(), &is_new);
    if (is_new && !frames.empty()) {
      try {
        peers_.SetAddress(routing_id, frames[0].gets("Peer-Address"));
      } catch (const zmq::error_t&) {  // not a TCP peer
      }
    }
    if (!admitted) {  // quarantined: over its rejection budget, dropped unread
      ++counters_.rejected["rate_limited"];
      return true;
    }
    if (frames.size() != 1) {
      Reject("framing", routing_id, std::to_string(frames.size()) + " body frames, want 1");
      return true;
    }
    Handle(routing_id, frames[0]);
    return true;
  }

  std::string Describe(const std::string& routing_id) const {
    auto it = routing_to_session_.find(routing_id);
    if (it != routing_to_session_.end()) {
      auto s = sessions_.find(it->second);
      if (s != sessions_.end()) return "worker " + s->second.name + " (" + s->second.peer + ")";
    }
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
    Send(routing_id, envelope);
  }

  bool Send(const std::string& routing_id, const LearnerEnvelope& envelope) {
    const std::string bytes = Serialize(envelope);
    try {
      if (!socket_.send(zmq::buffer(routing_id), zmq::send_flags::sndmore | zmq::send_flags::dontwait)) {
        ++counters_.send_failures;
        return false;
      }
      socket_.send(zmq::buffer(bytes), zmq::send_flags::dontwait);
      return true;
    } catch (const zmq::error_t&) {  // EHOSTUNREACH: the peer is gone (ROUTER_MANDATORY)
      ++counters_.send_failures;
      return false;
    }
  }

  // Agent-steps a batch answering session s's grant may hold: the grant, plus the episodes
  // that were in flight when it was met (each of its environments finishes one).
  int64_t MaxSteps(const Session& s) const {
    return s.granted + static_cast<int64_t>(s.num_envs) * spec_.num_agents * (spec_.horizon + 1);
  }

  // Frames above kSmallFrameBytes are trajectories: refused before they are parsed unless their
  // session holds a grant they fit, so a worker cannot make the learner decode more than it asked for.
  bool AdmitFrameSize(const std::string& routing_id, const zmq::message_t& frame) {
    if (frame.size() <= kSmallFrameBytes) return true;
    const std::optional<uint64_t> id = PeekSession(frame.data(), frame.size());
    auto it = id ? sessions_.find(*id) : sessions_.end();
    if (it == sessions_.end() || it->second.granted == 0) {
      Reject("no_grant", routing_id, std::to_string(frame.size()) + " bytes from a session that holds no grant");
      return false;
    }
    Session& session = it->second;
    const int64_t limit = MaxTrajectoryFrameBytes(spec_, MaxSteps(session));
    if (static_cast<int64_t>(frame.size()) <= limit) return true;
    Reject("oversized", routing_id,
           std::to_string(frame.size()) + " bytes, more than the " + std::to_string(limit) + " its grant allows");
    session.granted = 0;  // it answered; the grant goes to whoever asks next
    session.wants_grant = true;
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
    auto it = sessions_.find(envelope.session());
    if (envelope.session() == 0 || it == sessions_.end()) {
      Reject("unknown_session", routing_id, "session " + std::to_string(envelope.session()) + " is not known");
      Refuse(routing_id, "unknown session: join again", true);
      return;
    }
    Session& session = it->second;
    // A worker that reconnected has a new routing id; the session token is what identifies it.
    if (session.routing_id != routing_id) {
      routing_to_session_.erase(session.routing_id);
      session.routing_id = routing_id;
      routing_to_session_[routing_id] = session.id;
    }
    session.last_seen = Clock::now();
    if (envelope.has_goodbye()) {
      spdlog::info("worker {} left ({})", session.name, SafeName(envelope.goodbye().reason()));
      Depart(session.id);
      return;
    }
    if (!shutting_down_.empty()) {
      SendShutdown(routing_id);
      return;
    }
    if (envelope.has_heartbeat()) {
      // The worker says which weights it holds: if it missed some, the next grant carries them.
      session.weights_version = envelope.heartbeat().policy_version();
      // An idle worker that we think holds a grant lost it (a dropped send): grant again.
      if (session.granted == 0 || Millis(Clock::now() - session.grant_time) > 2.0 * runtime_.heartbeat_ms()) {
        session.granted = 0;
        session.wants_grant = true;
      }
      return;
    }
    Ingest(session, envelope.trajectories());
  }

  void Join(const std::string& routing_id, const Hello& hello, zmq::message_t& frame) {
    if (sessions_.size() >= 4096) {
      Reject("too_many_workers", routing_id, "4096 sessions are open");
      return;
    }
    if (hello.num_envs() < 0 || hello.num_envs() > 65536) {
      Reject("invalid_hello", routing_id, "num_envs " + std::to_string(hello.num_envs()) + " outside [0, 65536]");
      Refuse(routing_id, "num_envs must be in [0, 65536]", false);
      return;
    }
    // A second Hello from the same connection replaces its old session.
    if (auto old = routing_to_session_.find(routing_id); old != routing_to_session_.end()) {
      Depart(old->second);
    }
    Session session;
    do {
      session.id = session_rng_();
    } while (session.id == 0 || sessions_.count(session.id));
    session.routing_id = routing_id;
    session.name = SafeName(hello.worker_name());
    try {
      session.peer = frame.gets("Peer-Address");
    } catch (const zmq::error_t&) {
      session.peer.assign(1, '?');  // not = "?": GCC 12 -Wrestrict false positive
    }
    session.incarnation = hello.incarnation();
    session.num_envs = hello.num_envs() > 0 ? hello.num_envs() : ppo_.rollout_envs();
    session.joined = session.last_seen = Clock::now();
    session.joined_version = learner_.policy_version();
    session.weights_version = learner_.policy_version();
    LearnerEnvelope envelope;
    Assignment* assignment = envelope.mutable_assignment();
    assignment->set_session(session.id);
    *assignment->mutable_config() = config_;
    assignment->set_stream_seed(DeriveSeed(config_.seed() ^ incarnation_, 0x3000 + counters_.sessions_joined));
    *assignment->mutable_weights() = weights_;
    assignment->set_heartbeat_ms(runtime_.heartbeat_ms());
    if (!Send(routing_id, envelope)) return;
    ++counters_.sessions_joined;
    spdlog::info("worker {} joined from {} (session {:016x}, policy v{}, {} workers)", session.name, session.peer,
                 session.id, session.joined_version, sessions_.size() + 1);
    routing_to_session_[routing_id] = session.id;
    sessions_.emplace(session.id, std::move(session));
  }

  void Depart(uint64_t id) {
    auto it = sessions_.find(id);
    if (it == sessions_.end()) return;
    departed_.push_back(it->second.ToJson(false));
    if (departed_.size() > 256) departed_.pop_front();
    routing_to_session_.erase(it->second.routing_id);
    sessions_.erase(it);
  }

  void Ingest(Session& session, const TrajectoryData& data) {
    if (data.sequence() <= session.last_sequence) {
      Reject("duplicate", session.routing_id,
             "sequence " + std::to_string(data.sequence()) + " after " + std::to_string(session.last_sequence));
      return;
    }
    session.last_sequence = data.sequence();
    if (session.granted == 0) {
      Reject("no_grant", session.routing_id, "a batch from a session that holds no grant");
      return;
    }
    BatchContext context;
    context.current_version = learner_.policy_version();
    context.reward_shaping = ppo_.reward_shaping();
    context.max_steps = MaxSteps(session);
    session.granted = 0;
    session.wants_grant = true;
    if (auto refusal = CheckTrajectoryData(data, spec_, context)) {  // garbage is refused, even if late
      Reject(refusal->reason, session.routing_id, refusal->detail);
      return;
    }
    const uint64_t version = data.policy_version();
    if (context.current_version - version > MaxLag()) {
      ++counters_.stale_batches;
      counters_.stale_steps += data.action_size();
      return;
    }
    if (options_.verify_behaviour) {
      auto behaviour = behaviour_.find(version);
      if (behaviour == behaviour_.end()) {
        Reject("unverifiable_version", session.routing_id,
               "policy v" + std::to_string(version) + " is no longer held, so its log-probabilities cannot be checked");
        return;
      }
      if (auto refusal =
              CheckBehaviourLogProbs(data, *behaviour->second, runtime_.log_prob_audit_fraction(), audit_rng_())) {
        Reject(refusal->reason, session.routing_id, refusal->detail);
        return;
      }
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

  uint64_t MaxLag() const { return runtime_.mode() == RuntimeConfig::SYNC ? 0 : runtime_.max_policy_lag(); }

  // The weights workers get from now on, and the actors whose data can still be checked.
  void PublishWeights() {
    weights_ = learner_.ExportActor();
    const uint64_t version = learner_.policy_version();
    behaviour_[version] = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(weights_));
    while (!behaviour_.empty() && behaviour_.begin()->first + MaxLag() < version) behaviour_.erase(behaviour_.begin());
  }

  void DropSilentSessions() {
    const auto now = Clock::now();
    std::vector<uint64_t> silent;
    for (const auto& [id, session] : sessions_) {
      if (Millis(now - session.last_seen) > runtime_.worker_timeout_ms()) silent.push_back(id);
    }
    for (uint64_t id : silent) {
      spdlog::warn("worker {} ({}) silent for over {} ms: dropped", sessions_[id].name, sessions_[id].peer,
                   runtime_.worker_timeout_ms());
      ++counters_.sessions_timed_out;
      Depart(id);
    }
  }

  void GrantWork() {
    const uint64_t version = learner_.policy_version();
    const auto now = Clock::now();
    const bool sync = runtime_.mode() == RuntimeConfig::SYNC;
    int64_t outstanding = 0;
    double oldest_ms = 0;
    for (const auto& [id, s] : sessions_) {
      if (s.granted > 0 && s.grant_version == version) {
        outstanding += s.granted;
        oldest_ms = std::max(oldest_ms, Millis(now - s.grant_time));
      }
    }
    for (auto& [id, s] : sessions_) {
      if (!s.wants_grant) continue;
      int64_t steps = runtime_.grant_steps() > 0
                          ? runtime_.grant_steps()
                          : std::max<int64_t>(1, (ppo_.batch_steps() + sessions_.size() - 1) / sessions_.size());
      if (sync) {
        const int64_t need = ppo_.batch_steps() - pending_steps_ - outstanding;
        if (need > 0) {
          steps = std::min(steps, need);
        } else if (oldest_ms <= runtime_.straggler_ms()) {
          continue;  // the batch is fully granted: wait for it rather than make stale data
        }
      }
      LearnerEnvelope envelope;
      Grant* grant = envelope.mutable_grant();
      grant->set_policy_version(version);
      grant->set_min_steps(steps);
      if (s.weights_version != version) *grant->mutable_weights() = weights_;
      s.wants_grant = false;  // a heartbeat asks again if this send is lost
      if (!Send(s.routing_id, envelope)) continue;
      s.weights_version = version;
      s.granted = steps;
      s.grant_version = version;
      s.grant_time = now;
      outstanding += steps;
    }
  }

  void MaybeUpdate() {
    if (pending_steps_ < ppo_.batch_steps()) return;
    const uint64_t version = learner_.policy_version();
    TrajectoryBatch batch;
    double lag_sum = 0;
    uint64_t lag_max = 0;
    for (const auto& part : pending_) {
      const uint64_t lag = version - part.policy_version;
      lag_sum += static_cast<double>(lag) * part.steps();
      lag_max = std::max(lag_max, lag);
      batch.Append(part);
    }
    pending_.clear();
    pending_steps_ = 0;
    UpdateStats stats;
    try {
      stats = learner_.Update(batch, agent_steps_);
    } catch (const UpdateError& e) {  // the learner is as it was before the update
      ++counters_.dropped_updates;
      counters_.dropped_update_steps += batch.steps();
      spdlog::error("{}: batch of {} agent-steps dropped", e.what(), batch.steps());
      return;
    }
    PublishWeights();
    agent_steps_ += batch.steps();
    counters_.trained_steps += batch.steps();
    episodes_ += batch.episodes;
    ++updates_;
    const double episodes = static_cast<double>(batch.episodes);
    const double risk = batch.bayes_risk_sum / episodes;
    const double error = batch.wrong_sum / (episodes * spec_.num_agents);
    risk_avg_ = have_avg_ ? 0.8 * risk_avg_ + 0.2 * risk : risk;
    error_avg_ = have_avg_ ? 0.8 * error_avg_ + 0.2 * error : error;
    have_avg_ = true;
    MetricsRow row{
        updates_, agent_steps_, episodes_, Wall(), risk, error, batch.samples_sum / (episodes * spec_.num_agents),
        stats};
    row.policy_lag_mean = lag_sum / static_cast<double>(batch.steps());
    row.policy_lag_max = lag_max;
    row.workers = static_cast<int>(sessions_.size());
    run_dir_->AppendMetrics(row);
    last_row_ = row;  // for metrics.prom
    if (updates_ % static_cast<uint64_t>(runtime_.checkpoint_every()) == 0) {
      bool best = false;
      try {
        best =
            best_checkpoint_->SaveCheckpoints(weights_, risk_avg_, Snapshot(), runtime_.keep_checkpoints(), *run_dir_);
      } catch (const WeightsError& e) {  // cannot happen for the learner's own actor; never fatal
        spdlog::error("validation: {}", e.what());
      } catch (const CheckpointError& e) {  // e.g. a full disk: keep training, keep the old files
        ++counters_.checkpoint_failures;
        spdlog::error("{}", e.what());
      }
      if (const auto& v = best_checkpoint_->last_validation(); v && best_checkpoint_->validating()) {
        spdlog::info("validation at update {}: Bayes risk {:.4f} ± {:.4f}{}", updates_, v->bayes_risk.mean,
                     v->bayes_risk.ci95, best ? " (best so far)" : "");
      }
    }
    WriteIngest();
    if (options_.on_update) {
      const double secs = std::chrono::duration<double>(Clock::now() - start_).count();
      TrainProgress progress{agent_steps_,
                             total_,
                             episodes_,
                             updates_,
                             learner_.policy_version(),
                             Wall(),
                             secs > 0 ? (agent_steps_ - steps_at_start_) / secs : 0.0,
                             risk_avg_,
                             error_avg_,
                             static_cast<int>(sessions_.size())};
      if (const auto& v = best_checkpoint_->last_validation()) {
        progress.validation_risk = v->bayes_risk.mean;
        progress.best_validation_risk = best_checkpoint_->best_risk();
      }
      options_.on_update(progress);
    }
  }

  Checkpoint Snapshot() {
    Checkpoint checkpoint;
    *checkpoint.mutable_config() = config_;
    learner_.SaveState(checkpoint);
    checkpoint.set_agent_steps(agent_steps_);
    checkpoint.set_episodes(episodes_);
    checkpoint.set_updates(updates_);
    checkpoint.set_wall_seconds(Wall());
    checkpoint.set_best_bayes_risk(best_checkpoint_->best_risk());
    return checkpoint;
  }

  void WriteIngest() {
    last_ingest_write_ = Clock::now();
    nlohmann::json j;
    j["wall_seconds"] = Wall();
    j["decoded_steps"] = counters_.decoded_steps;
    j["policy_version"] = learner_.policy_version();
    j["agent_steps"] = agent_steps_;
    j["updates"] = updates_;
    j["accepted_batches"] = counters_.accepted_batches;
    j["accepted_steps"] = counters_.accepted_steps;
    j["trained_steps"] = counters_.trained_steps;
    j["pending_steps"] = pending_steps_;
    j["stale_batches"] = counters_.stale_batches;
    j["stale_steps"] = counters_.stale_steps;
    j["send_failures"] = counters_.send_failures;
    j["checkpoint_failures"] = counters_.checkpoint_failures;
    j["dropped_updates"] = counters_.dropped_updates;
    j["dropped_update_steps"] = counters_.dropped_update_steps;
    j["metrics_write_failures"] = run_dir_->metrics_write_failures();
    j["sessions_joined"] = counters_.sessions_joined;
    j["sessions_timed_out"] = counters_.sessions_timed_out;
    j["curve"] = !options_.curve_secret.empty();
    j["zap_admitted"] = counters_.zap_admitted;
    j["zap_refused"] = counters_.zap_refused;
    j["rejected"] = counters_.rejected;
    j["peers_tracked"] = peers_.size();
    j["peers"] = nlohmann::json::array();  // the connections with the most rejected messages
    for (const PeerStats& p : peers_.Worst(16)) {
      j["peers"].push_back({{"routing_id", Hex(p.routing_id)},
                            {"address", p.address},
                            {"messages", p.messages},
                            {"bytes", p.bytes},
                            {"rejected", p.rejected},
                            {"rate_limited", p.rate_limited}});
    }
    j["workers"] = nlohmann::json::array();
    for (const auto& [id, s] : sessions_) j["workers"].push_back(s.ToJson(true));
    for (const auto& s : departed_) j["workers"].push_back(s);
    try {
      WriteFileAtomically((std::filesystem::path(options_.run_dir) / "ingest.json").string(), j.dump(1) + "\n");
    } catch (const CheckpointError& e) {
      spdlog::error("{}", e.what());
    }
  }

  // <run_dir>/metrics.prom for node_exporter's textfile collector (learner/run_metrics.h): the
  // counters of ingest.json and the newest metrics.csv row, in the Prometheus text format.
  void WriteMetricsFile(bool finished) {
    RunMetricsSnapshot snapshot;
    snapshot.driver = "learner";
    snapshot.progress = {agent_steps_, total_, episodes_, updates_,   learner_.policy_version(),
                         Wall(),       0.0,    risk_avg_, error_avg_, static_cast<int>(sessions_.size())};
    if (const auto& v = best_checkpoint_->last_validation()) {
      snapshot.progress.validation_risk = v->bayes_risk.mean;
      snapshot.progress.best_validation_risk = best_checkpoint_->best_risk();
    }
    snapshot.last_update = last_row_;
    snapshot.dropped_updates = counters_.dropped_updates;
    snapshot.metrics_write_failures = run_dir_->metrics_write_failures();
    snapshot.finished = finished;
    snapshot.ingest = &counters_;
    snapshot.received_bytes = received_bytes_;
    snapshot.pending_steps = pending_steps_;
    snapshot.peers_tracked = peers_.size();
    metrics_file_.Write(snapshot);
  }

  ExperimentConfig config_;
  LearnerOptions options_;
  EnvSpec spec_;
  PpoConfig ppo_;
  RuntimeConfig runtime_;
  PpoLearner learner_;
  std::optional<RunDirectory> run_dir_;
  std::optional<BestCheckpoint> best_checkpoint_;
  zmq::context_t context_{1};
  zmq::socket_t socket_;
  zmq::socket_t monitor_{context_, zmq::socket_type::pair};
  std::unique_ptr<ZapHandler> zap_;  // declared after the sockets' context: stopped before it
  uint64_t incarnation_ = 0, total_ = 0;
  std::mt19937_64 session_rng_{std::random_device{}()};
  std::mt19937_64 audit_rng_{std::random_device{}()};  // which steps are audited: unknown to workers
  ActorWeights weights_;
  std::map<uint64_t, std::shared_ptr<const ActorNetwork>> behaviour_;  // by policy version
  std::unordered_map<uint64_t, Session> sessions_;
  std::unordered_map<std::string, uint64_t> routing_to_session_;
  std::deque<nlohmann::json> departed_;
  std::vector<TrajectoryBatch> pending_;
  int64_t pending_steps_ = 0;
  uint64_t agent_steps_ = 0, episodes_ = 0, updates_ = 0, steps_at_start_ = 0;
  double wall_offset_ = 0, resumed_best_risk_ = std::numeric_limits<double>::infinity();
  double risk_avg_ = 0, error_avg_ = 0;
  bool have_avg_ = false;
  std::string shutting_down_;  // non-empty once the run is over: every message gets a Shutdown
  Clock::time_point start_ = Clock::now(), last_ingest_write_ = Clock::now();
  IngestCounters counters_;
  WarningLimiter warnings_;
  PeerLedger peers_{static_cast<double>(runtime_.peer_rejects_per_s())};
  RunMetricsFile metrics_file_{options_.run_dir};
  std::optional<MetricsRow> last_row_;
  uint64_t received_bytes_ = 0;
};

}  // namespace

LearnerReport RunLearner(const ExperimentConfig& config, const LearnerOptions& options) {
  Learner learner(config, options);
  return learner.Run();
}

}  // namespace marla
