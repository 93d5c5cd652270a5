#include "field/field_server.h"

#include <spdlog/spdlog.h>

#include <memory>
#include <optional>
#include <random>
#include <set>
#include <stdexcept>
#include <zmq.hpp>

#include "env/rng.h"
#include "env/scenario_identity.h"
#include "field/field_metrics.h"
#include "field/field_wire.h"
#include "field/peer_endpoint.h"
#include "field/replay.h"
#include "field/results_file.h"
#include "process/quoted.h"
#include "wire/curve.h"

namespace marla {
namespace {

using Clock = std::chrono::steady_clock;

enum class Status { kActive, kStopped, kOut };

struct Seat {
  std::string routing;   // ZeroMQ routing id of the process holding the seat, "" for none
  std::string endpoint;  // where its peers reach it
  bool joined = false;   // holds the seat (plays from the next episode it is there at)
};

class Field {
 public:
  explicit Field(const FieldOptions& options)
      : o_(options),
        k_(options.spec.num_agents),
        scenario_(options.spec.Describe()),
        identity_(ScenarioIdentity(options.spec)),
        prior_cdf_(PriorCdf(options.spec)),
        zap_(options.curve_secret.empty() ? nullptr : std::make_unique<ZapHandler>(context_, options.allowed)),
        socket_(context_, zmq::socket_type::router),
        seats_(k_),
        status_(k_, Status::kOut),
        agent_out_(k_, 0) {
    ConfigureFieldSocket(socket_);
    if (zap_) MakeCurveServer(socket_, o_.curve_secret);
    socket_.set(zmq::sockopt::router_mandatory, 1);
    socket_.bind(o_.bind);
    endpoint_ = socket_.get(zmq::sockopt::last_endpoint);
    if (!o_.agent_public.empty() && static_cast<int>(o_.agent_public.size()) != k_) {
      throw std::invalid_argument("FieldOptions.agent_public: " + std::to_string(o_.agent_public.size()) +
                                  " keys for a team of " + std::to_string(k_));
    }
    std::random_device device;
    token_ = o_.team_token != 0 ? o_.team_token : (static_cast<uint32_t>(device()) & 0x7FFFFFFFu) | 1u;
    if (o_.on_bound) o_.on_bound(endpoint_);
  }

  FieldReport Run() {
    const Clock::time_point start = Clock::now();
    if (o_.replay) {
      for (int64_t n : o_.replay->episodes()) {
        if (static_cast<int64_t>(schedule_.size()) < o_.episodes) schedule_.push_back(n);
      }
    } else {
      for (int64_t n = 0; n < o_.episodes; ++n) schedule_.push_back(n);
    }
    if (!o_.results_path.empty()) OpenResults();
    if (!o_.metrics_path.empty()) metrics_.emplace(o_.metrics_path);
    WriteMetrics(false);
    spdlog::info("field on {}: {} episodes of {}, seed {}; waiting for {} agents", endpoint_, o_.episodes, scenario_,
                 o_.seed, k_);
    if (!WaitForSeats(o_.join_timeout)) {
      report_.exit_code = 2;
      report_.reason =
          "agents " + MissingSeats() + " did not join within " + std::to_string(o_.join_timeout.count()) + " ms";
      return Finish(start);
    }
    Clock::time_point last_progress = Clock::now();
    for (int64_t n : schedule_) {
      if (Stopped()) break;
      if (results_ && results_->done().count(n)) continue;
      if (fresh_vacancy_) {  // once per vacancy: a dead agent's seat does not slow every episode
        fresh_vacancy_ = false;
        WaitForSeats(o_.rejoin_wait);
      }
      FieldEpisode episode = PlayEpisode(n);
      if (Stopped()) break;
      risks_.push_back(episode.score.bayes_risk);
      for (int k = 0; k < k_; ++k) agent_out_[k] += episode.out[k];
      if (results_) results_->Append(episode);
      if (o_.on_episode) o_.on_episode(episode);
      report_.records.push_back(std::move(episode));
      if (metrics_ && metrics_->Due()) WriteMetrics(false);
      if (Clock::now() - last_progress > std::chrono::seconds(10)) {
        last_progress = Clock::now();
        const MeanCi risk = MeanWithCi(risks_);
        spdlog::info("field: {}/{} episodes, Bayes risk {:.4f} ± {:.4f}", risks_.size(), schedule_.size(), risk.mean,
                     risk.ci95);
      }
    }
    FieldEnvelope shutdown;
    shutdown.mutable_shutdown();
    for (int k = 0; k < k_; ++k) {
      if (!seats_[k].routing.empty()) Send(seats_[k].routing, shutdown);
    }
    report_.reason = Stopped() ? "stopped" : "all episodes played";
    return Finish(start);
  }

 private:
  bool Stopped() const { return o_.stop && o_.stop->load(); }

  FieldReport Finish(Clock::time_point start) {
    report_.episodes = static_cast<int64_t>(risks_.size());
    report_.bayes_risk = MeanWithCi(risks_);
    report_.seconds = std::chrono::duration<double>(Clock::now() - start).count();
    WriteMetrics(true);
    return report_;
  }

  // The results file resumed (or begun): its episodes are skipped and their risks counted.
  void OpenResults() {
    const std::set<int64_t> scheduled(schedule_.begin(), schedule_.end());
    results_.emplace(
        o_.results_path, o_.spec, [&scheduled](int64_t n) { return scheduled.count(n) > 0; },
        [this](int64_t n) { return o_.replay ? o_.replay->anomaly(n) : DrawAnomaly(prior_cdf_, o_.seed, n); });
    risks_ = results_->done_risks();
    report_.resumed = static_cast<int64_t>(risks_.size());
    if (report_.resumed > 0) {
      spdlog::info("field: resuming {}: {} of the {} episodes are scored there", o_.results_path, report_.resumed,
                   schedule_.size());
    }
  }

  void WriteMetrics(bool finished) {
    if (!metrics_) return;
    FieldMetricsSnapshot snapshot;
    snapshot.report = &report_;
    snapshot.bayes_risk = MeanWithCi(risks_);
    snapshot.episodes = static_cast<int64_t>(risks_.size());
    snapshot.planned = static_cast<int64_t>(schedule_.size());
    snapshot.agents = k_;
    for (const Seat& seat : seats_) snapshot.seated += seat.joined ? 1 : 0;
    snapshot.agent_out = agent_out_;
    snapshot.finished = finished;
    metrics_->Write(snapshot);
  }

  std::string MissingSeats() const {
    std::string missing;
    for (int k = 0; k < k_; ++k) {
      if (!seats_[k].joined) missing += (missing.empty() ? "" : ", ") + std::to_string(k);
    }
    return missing;
  }

  bool WaitForSeats(std::chrono::milliseconds timeout) {
    const Clock::time_point deadline = Clock::now() + timeout;
    while (!MissingSeats().empty()) {
      if (Stopped() || Clock::now() >= deadline) return false;
      Pump(deadline);
    }
    return true;
  }

  FieldEpisode PlayEpisode(int64_t n) {
    FieldEpisode episode;
    episode.episode = n;
    episode.anomaly = o_.replay ? o_.replay->anomaly(n) : DrawAnomaly(prior_cdf_, o_.seed, n);
    episode.samples.assign(k_, 0);
    episode.declarations.assign(k_, kNoDeclaration);
    episode.out.assign(k_, 0);
    current_ = &episode;
    noise_.clear();
    for (int k = 0; k < k_; ++k) {
      noise_.push_back(NoiseStream(o_.seed, n, k));
      status_[k] = seats_[k].joined ? Status::kActive : Status::kOut;
      episode.out[k] = status_[k] == Status::kOut ? 1 : 0;
    }
    round_ = 0;
    while (AnyActive() && !Stopped()) {
      ++round_;
      ++report_.rounds;
      FieldEnvelope envelope;
      FieldRound& round = *envelope.mutable_round();
      round.set_episode(static_cast<uint32_t>(n));
      round.set_round(static_cast<uint32_t>(round_));
      round.set_team_token(token_);
      for (int k = 0; k < k_; ++k) {
        round.add_alive(status_[k] != Status::kOut);
        round.add_peer_endpoint(seats_[k].endpoint);
      }
      waiting_.clear();
      for (int k = 0; k < k_; ++k) {
        if (status_[k] == Status::kOut) continue;
        if (status_[k] == Status::kActive) waiting_.insert(k);
        Send(seats_[k].routing, envelope);
      }
      const Clock::time_point deadline = Clock::now() + o_.act_deadline;
      while (!waiting_.empty() && Clock::now() < deadline && !Stopped()) Pump(deadline);
      for (int k : std::set<int>(waiting_)) {
        ++report_.agent_timeouts;
        Drop(k, "no action for round " + std::to_string(round_) + " of episode " + std::to_string(n) + " within " +
                    std::to_string(o_.act_deadline.count()) + " ms");
      }
    }
    episode.rounds = round_;
    episode.score = ScoreEpisode(o_.spec, episode.anomaly, episode.samples, episode.declarations);
    FieldEnvelope end;
    end.mutable_episode_end()->set_episode(static_cast<uint32_t>(n));
    for (int k = 0; k < k_; ++k) {
      if (status_[k] != Status::kOut) Send(seats_[k].routing, end);
    }
    current_ = nullptr;
    return episode;
  }

  bool AnyActive() const {
    for (Status s : status_) {
      if (s == Status::kActive) return true;
    }
    return false;
  }

  // Handles what arrives until `deadline` or until a message was handled.
  void Pump(Clock::time_point deadline) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
    zmq::pollitem_t item{socket_.handle(), 0, ZMQ_POLLIN, 0};
    PollOrInterrupted(&item, 1, std::chrono::milliseconds(std::max<int64_t>(0, std::min<int64_t>(left.count(), 100))));
    if (!(item.revents & ZMQ_POLLIN)) return;
    zmq::message_t routing, payload;
    if (!socket_.recv(routing, zmq::recv_flags::dontwait)) return;
    bool well_formed = routing.more();
    if (well_formed) {
      (void)socket_.recv(payload, zmq::recv_flags::dontwait);
      while (payload.more()) {  // more frames than the protocol has: drain and refuse
        well_formed = false;
        (void)socket_.recv(payload, zmq::recv_flags::dontwait);
      }
    }
    const std::optional<AgentEnvelope> envelope =
        well_formed ? ParseAgentEnvelope(payload) : std::optional<AgentEnvelope>();
    if (!envelope) {
      ++report_.refused;
      return;
    }
    const std::string id = routing.to_string();
    if (envelope->has_hello()) {
      // CURVE: the ZAP handler's user id is the client's public key (wire/curve.h).
      const char* key = zap_ ? zmq_msg_gets(payload.handle(), "User-Id") : nullptr;
      HandleHello(id, envelope->hello(), key ? key : "");
    } else if (envelope->has_act()) {
      HandleAct(id, envelope->act());
    } else {
      ++report_.refused;
    }
  }

  // Why a hello cannot take its seat, or "" when it can.
  std::string HelloProblem(const AgentHello& hello, const std::string& key) const {
    const int64_t k = hello.agent();
    if (!hello.has_agent() || k < 0 || k >= k_) {
      return "agent " + std::to_string(k) + " out of range 0.." + std::to_string(k_ - 1);
    }
    if (!hello.has_scenario_identity()) {
      return "the hello carries no scenario identity (a marla-agent older than this field?)";
    }
    if (const std::string difference = ScenarioDifference(identity_, hello.scenario_identity()); !difference.empty()) {
      return "scenario differs in " + difference;
    }
    if (const std::string problem = PeerEndpointProblem(hello.peer_endpoint()); !problem.empty()) {
      return "peer_endpoint " + Quoted(hello.peer_endpoint()) + " " + problem;
    }
    if (!o_.agent_public.empty() && key != o_.agent_public[static_cast<size_t>(k)]) {
      return "agent " + std::to_string(k) + "'s seat needs agent " + std::to_string(k) +
             "'s key; this process holds another team member's";
    }
    return "";
  }

  void HandleHello(const std::string& id, const AgentHello& hello, const std::string& key) {
    const std::string problem = HelloProblem(hello, key);
    if (problem.empty()) {
      const int k = static_cast<int>(hello.agent());
      Seat& seat = seats_[k];
      if (seat.joined && seat.routing != id) {
        // A new process for the seat: the old one is gone or an impostor; the new one plays from
        // the next episode, and the old one leaves the current episode now.
        if (current_ && status_[k] != Status::kOut) Drop(k, "agent " + std::to_string(k) + " joined again");
      }
      seat.routing = id;
      seat.endpoint = hello.peer_endpoint();
      seat.joined = true;
      ++report_.joins;
      spdlog::info("field: agent {} joined, peers reach it at {}", k, seat.endpoint);
      if (o_.on_join) o_.on_join(k, seat.endpoint);
      return;
    }
    ++report_.refused;
    ++report_.refused_hellos;
    // At most one warning a second: a flood of bad hellos must not flood the log.
    const Clock::time_point now = Clock::now();
    if (now - last_refusal_warning_ >= std::chrono::seconds(1)) {
      spdlog::warn("field: refused an agent: {}{}", problem,
                   unlogged_refusals_ ? " (and " + std::to_string(unlogged_refusals_) +
                                            " more refused since the last "
                                            "warning)"
                                      : "");
      last_refusal_warning_ = now;
      unlogged_refusals_ = 0;
    } else {
      ++unlogged_refusals_;
    }
    FieldEnvelope refusal;
    refusal.mutable_dropped()->set_reason(problem);
    refusal.mutable_dropped()->set_final(true);
    Send(id, refusal);
  }

  void HandleAct(const std::string& id, const AgentAct& act) {
    int k = -1;
    for (int j = 0; j < k_; ++j) {
      if (seats_[j].joined && seats_[j].routing == id) k = j;
    }
    if (k < 0) {
      ++report_.refused;
      return;
    }
    if (!current_ || act.episode() != current_->episode || act.round() != static_cast<uint32_t>(round_) ||
        !waiting_.count(k)) {
      ++report_.stale;
      return;
    }
    const int m = o_.spec.num_processes;
    if (act.has_sample()) {
      const int32_t p = act.sample();
      if (p < 0 || p >= m || !o_.spec.can_sample(k, p) || current_->samples[k] >= o_.spec.horizon) {
        ++report_.refused;
        Drop(k, "agent " + std::to_string(k) + " asked for process " + std::to_string(p) + ", which it cannot sample");
        return;
      }
      double value = 0.0;
      if (o_.replay) {
        const std::optional<double> recorded = o_.replay->Value(current_->episode, k, current_->samples[k], p);
        if (!recorded) {
          ++report_.replay_missing;
          Drop(k, "the replay has no value of process " + std::to_string(p) + " for sample " +
                      std::to_string(current_->samples[k]) + " of agent " + std::to_string(k) + " in episode " +
                      std::to_string(current_->episode));
          return;
        }
        value = *recorded;
      } else {
        value = DrawObservation(o_.spec, p == current_->anomaly, noise_[k]);
      }
      FieldEnvelope reply;
      FieldObservation& observation = *reply.mutable_observation();
      observation.set_episode(act.episode());
      observation.set_round(act.round());
      observation.set_value(value);
      ++current_->samples[k];
      waiting_.erase(k);
      Send(id, reply);
      return;
    }
    const int32_t d = act.declaration();
    const bool valid =
        act.has_declaration() &&
        (d == kNotMine ? o_.spec.declaration == NOT_MINE
                       : d >= 0 && d < m && (o_.spec.declaration != NOT_MINE || o_.spec.can_sample(k, d)));
    if (!valid) {
      ++report_.refused;
      Drop(k, "agent " + std::to_string(k) + " declared " + std::to_string(d) + ", which the scenario does not allow");
      return;
    }
    current_->declarations[k] = d;
    status_[k] = Status::kStopped;
    waiting_.erase(k);
  }

  // Puts agent k out of the current episode and tells it so; it may join again.
  void Drop(int k, const std::string& reason) {
    spdlog::warn("field: agent {} is out of the episode: {}", k, reason);
    status_[k] = Status::kOut;
    waiting_.erase(k);
    if (current_) current_->out[k] = 1;
    Seat& seat = seats_[k];
    seat.joined = false;
    fresh_vacancy_ = true;
    FieldEnvelope envelope;
    envelope.mutable_dropped()->set_reason(reason);
    envelope.mutable_dropped()->set_final(false);
    Send(seat.routing, envelope);
  }

  void Send(const std::string& routing, const FieldEnvelope& envelope) {
    if (routing.empty()) return;
    const std::string bytes = Serialize(envelope);
    try {
      socket_.send(zmq::buffer(routing), zmq::send_flags::sndmore | zmq::send_flags::dontwait);
      socket_.send(zmq::buffer(bytes), zmq::send_flags::dontwait);
    } catch (const zmq::error_t&) {
      // EHOSTUNREACH (router_mandatory): the process is gone; its deadline will say so.
    }
  }

  const FieldOptions& o_;
  int k_;
  std::string scenario_, identity_;
  std::vector<double> prior_cdf_;
  Clock::time_point last_refusal_warning_{};
  int64_t unlogged_refusals_ = 0;
  zmq::context_t context_;
  std::unique_ptr<ZapHandler> zap_;  // before the socket: it answers the socket's handshakes
  zmq::socket_t socket_;
  std::string endpoint_;
  uint32_t token_ = 1;
  std::vector<Seat> seats_;
  std::vector<Status> status_;
  std::vector<Rng> noise_;
  std::set<int> waiting_;
  FieldEpisode* current_ = nullptr;
  int round_ = 0;
  bool fresh_vacancy_ = false;      // a seat emptied since the last wait for it
  std::vector<int64_t> schedule_;   // the episodes this run plays, in order
  std::vector<double> risks_;       // every scored episode's, a resumed file's first
  std::vector<int64_t> agent_out_;  // per agent: episodes it was put out of
  std::optional<FieldResultsFile> results_;
  std::optional<FieldMetricsFile> metrics_;
  FieldReport report_;
};

}  // namespace

FieldReport RunField(const FieldOptions& options) { return Field(options).Run(); }

}  // namespace marla
