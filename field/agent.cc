#include "field/agent.h"

#include <spdlog/spdlog.h>

#include <deque>
#include <memory>
#include <optional>
#include <random>
#include <set>
#include <utility>
#include <vector>
#include <zmq.hpp>

#include "env/rng.h"
#include "env/scenario_identity.h"
#include "env/vec_env.h"
#include "field/field_wire.h"
#include "field/peer_endpoint.h"
#include "field/peer_frame.h"
#include "process/quoted.h"
#include "wire/curve.h"

namespace marla {
namespace {

using Clock = std::chrono::steady_clock;
constexpr uint64_t kDropStream = 0xD409;
// Frames held before this agent knows its team's token (its first FieldRound), and frames per
// peer for episodes after the current one: both only ever need a handful, so the bounds are
// small and what they push out is counted.
constexpr size_t kMaxUnverifiedFrames = 64;
constexpr size_t kMaxFutureEpisodeFrames = 4;

std::unique_ptr<ZapHandler> MakeZap(const AgentOptions& o, zmq::context_t& context) {
  if (o.curve_secret.empty()) return nullptr;
  if (o.field_public.empty() || static_cast<int>(o.agent_public.size()) != o.spec.num_agents) {
    throw std::invalid_argument("CURVE needs the field's public key and all " + std::to_string(o.spec.num_agents) +
                                " agents' public keys");
  }
  std::set<std::string> peers;
  for (int j = 0; j < o.spec.num_agents; ++j) {
    if (j != o.agent) peers.insert(o.agent_public[j]);
  }
  return std::make_unique<ZapHandler>(context, std::move(peers));
}

class Agent {
 public:
  Agent(const AgentOptions& options, TeamPolicy& policy)
      : o_(options),
        policy_(policy),
        k_(options.spec.num_agents),
        env_(SpecObservedBy(options.spec, policy), 1, options.seed),
        zap_(MakeZap(options, context_)),
        field_(context_, zmq::socket_type::dealer),
        inbox_socket_(context_, zmq::socket_type::pull),
        peers_(k_),
        peer_endpoint_(k_),
        inbox_(k_),
        actions_(k_, 0),
        declarations_(k_, kRuleDeclaration),
        drop_rng_(DeriveSeed(options.seed, kDropStream, static_cast<uint64_t>(options.agent))) {
    if (o_.agent < 0 || o_.agent >= k_) {
      throw std::invalid_argument("agent " + std::to_string(o_.agent) + " out of range 0.." + std::to_string(k_ - 1));
    }
    if (!policy_.decentralized())
      throw std::invalid_argument(policy_.name() + " is centralized: it cannot be deployed");
    ConfigureFieldSocket(field_);
    if (zap_) MakeCurveClient(field_, o_.curve_secret, o_.field_public);
    field_.connect(o_.field);
    ConfigureFieldSocket(inbox_socket_);
    if (zap_) MakeCurveServer(inbox_socket_, o_.curve_secret);
    // Small, but not the frame size: the limit applies to ZMTP handshake frames too, and below a
    // few hundred bytes it breaks the handshake. DecodePeerFrame checks the size.
    inbox_socket_.set(zmq::sockopt::maxmsgsize, int64_t{1024});
    if (!o_.advertise.empty()) {
      if (const std::string problem = PeerEndpointProblem(o_.advertise); !problem.empty()) {
        throw std::invalid_argument("--advertise " + Quoted(o_.advertise) + " " + problem);
      }
    }
    inbox_socket_.bind(o_.bind);
    endpoint_ = o_.advertise.empty() ? inbox_socket_.get(zmq::sockopt::last_endpoint) : o_.advertise;
    if (const std::string problem = PeerEndpointProblem(endpoint_); !problem.empty()) {
      throw std::invalid_argument("the inbox's endpoint " + Quoted(endpoint_) + " " + problem +
                                  ": peers could not reach it; pass --advertise");
    }
  }

  AgentReport Run() {
    SayHello();
    Clock::time_point last_word = Clock::now();
    while (!Stopped()) {
      zmq::pollitem_t items[] = {{field_.handle(), 0, ZMQ_POLLIN, 0}, {inbox_socket_.handle(), 0, ZMQ_POLLIN, 0}};
      PollOrInterrupted(items, 2, std::chrono::milliseconds(100));
      if (items[1].revents & ZMQ_POLLIN) DrainInbox();
      if (!(items[0].revents & ZMQ_POLLIN)) {
        if (Clock::now() - last_word > o_.field_silence) {
          spdlog::warn("agent {}: no word from the field for {} ms; joining again", o_.agent, o_.field_silence.count());
          SayHello();
          last_word = Clock::now();
        }
        continue;
      }
      last_word = Clock::now();
      std::optional<FieldEnvelope> envelope = ReceiveFromField();
      if (!envelope) continue;
      if (!Handle(*envelope) || !HandlePending()) break;
    }
    if (Stopped() && report_.reason.empty()) report_.reason = "stopped";
    return report_;
  }

 private:
  bool Stopped() const { return o_.stop && o_.stop->load(); }

  void SayHello() {
    AgentEnvelope envelope;
    AgentHello& hello = *envelope.mutable_hello();
    hello.set_agent(o_.agent);
    hello.set_peer_endpoint(endpoint_);
    hello.set_scenario(o_.spec.Describe());
    hello.set_scenario_identity(ScenarioIdentity(o_.spec));
    hello.set_incarnation(std::random_device{}());
    SendToField(envelope);
    ++report_.joins;
    in_episode_ = false;
    read_up_to_ = {0, 0};
    for (auto& box : inbox_) box.clear();
  }

  void SendToField(const AgentEnvelope& envelope) {
    const std::string bytes = Serialize(envelope);
    (void)field_.send(zmq::buffer(bytes), zmq::send_flags::dontwait);
  }

  std::optional<FieldEnvelope> ReceiveFromField() {
    zmq::message_t frame;
    if (!field_.recv(frame, zmq::recv_flags::dontwait)) return std::nullopt;
    std::optional<FieldEnvelope> envelope = ParseFieldEnvelope(frame);
    if (!envelope) ++report_.refused["field_frame"];
    return envelope;
  }

  // Field messages that ended a wait for an observation, handled by the main loop.
  bool HandlePending() {
    std::vector<FieldEnvelope> pending;
    pending.swap(pending_);
    for (const FieldEnvelope& envelope : pending) {
      if (!Handle(envelope)) return false;
    }
    return true;
  }

  // Returns false when the agent is done (shutdown, or refused for good).
  bool Handle(const FieldEnvelope& envelope) {
    if (envelope.has_round()) {
      PlayRound(envelope.round());
    } else if (envelope.has_episode_end()) {
      if (in_episode_ && envelope.episode_end().episode() == episode_) ++report_.episodes;
      in_episode_ = false;
    } else if (envelope.has_dropped()) {
      const FieldDropped& dropped = envelope.dropped();
      if (dropped.final()) {
        report_.exit_code = 2;
        report_.reason = "the field refused this agent: " + dropped.reason();
        return false;
      }
      spdlog::warn("agent {}: dropped by the field ({}); joining again", o_.agent, dropped.reason());
      SayHello();
    } else if (envelope.has_shutdown()) {
      report_.reason = "the field ended the run";
      return false;
    }
    return true;
  }

  void PlayRound(const FieldRound& round) {
    if (round.alive_size() != k_ || round.peer_endpoint_size() != k_ || round.round() == 0) {
      ++report_.refused["field_round"];
      return;
    }
    const uint32_t n = round.episode(), r = round.round();
    if (!in_episode_ || n != episode_) {
      env_.BeginAgentEpisode(o_.agent, n);
      episode_ = n;
      in_episode_ = true;
      stopped_ = false;
    }
    round_ = r;
    if (token_ != round.team_token()) {
      token_ = round.team_token();
      std::deque<zmq::message_t> unverified;
      unverified.swap(unverified_);
      for (zmq::message_t& frame : unverified) Accept(frame);
    }
    for (int j = 0; j < k_; ++j) {
      if (j != o_.agent && round.peer_endpoint(j) != peer_endpoint_[j]) Reconnect(j, round.peer_endpoint(j));
    }
    ++report_.rounds;
    if (stopped_) {
      SendToPeers(round, own_symbol_);
      return;
    }
    if (r > 1) ReadPeers(round);
    const Clock::time_point decided_from = Clock::now();
    policy_.Act(env_, actions_, declarations_);
    const VecEnv::AgentAction action = env_.ResolveAgentAction(actions_[o_.agent], declarations_[o_.agent]);
    // A sample's symbol under QUANTIZED_EVIDENCE carries the value's bin: sent once it is known.
    if (action.symbol != kNoMessage) SendToPeers(round, action.symbol);
    AgentEnvelope envelope;
    AgentAct& act = *envelope.mutable_act();
    act.set_episode(n);
    act.set_round(r);
    if (action.sample) {
      act.set_sample(action.process_or_declaration);
    } else {
      act.set_declaration(action.process_or_declaration);
    }
    SendToField(envelope);
    report_.decision_seconds += std::chrono::duration<double>(Clock::now() - decided_from).count();
    ++report_.decisions;
    if (!action.sample) {
      env_.PlayAgentAction(action, 0.0);
      stopped_ = true;
      own_symbol_ = action.symbol;
      return;
    }
    const std::optional<double> value = AwaitObservation(n, r);
    if (!value) return;
    env_.PlayAgentAction(action, *value);
    if (env_.symbol_phase()) {  // symbols_after_sample: the symbol is chosen after the sample
      policy_.Act(env_, actions_, declarations_);
      SendToPeers(round, env_.ChooseAgentSymbol(actions_[o_.agent]));
    } else if (action.symbol == kNoMessage) {
      SendToPeers(round, env_.message_symbol(o_.agent));
    }
  }

  // Waits for the field's answer to this round's sample; other field messages are handled (a
  // drop or shutdown ends the wait).
  std::optional<double> AwaitObservation(uint32_t n, uint32_t r) {
    const Clock::time_point deadline = Clock::now() + o_.field_silence;
    while (!Stopped() && Clock::now() < deadline) {
      zmq::pollitem_t items[] = {{field_.handle(), 0, ZMQ_POLLIN, 0}, {inbox_socket_.handle(), 0, ZMQ_POLLIN, 0}};
      PollOrInterrupted(items, 2, std::chrono::milliseconds(100));
      if (items[1].revents & ZMQ_POLLIN) DrainInbox();
      if (!(items[0].revents & ZMQ_POLLIN)) continue;
      std::optional<FieldEnvelope> envelope = ReceiveFromField();
      if (!envelope) continue;
      if (envelope->has_observation() && envelope->observation().episode() == n &&
          envelope->observation().round() == r) {
        return envelope->observation().value();
      }
      if (envelope->has_dropped() || envelope->has_shutdown()) {
        pending_.push_back(std::move(*envelope));
        return std::nullopt;
      }
    }
    return std::nullopt;
  }

  // The alive peers' messages of round r - 1, each awaited until the deadline.
  void ReadPeers(const FieldRound& round) {
    const uint32_t wanted = round.round() - 1;
    const Clock::time_point deadline = Clock::now() + o_.peer_deadline;
    std::vector<int32_t> symbols(k_, kNoMessage);
    auto all_here = [&] {
      for (int j = 0; j < k_; ++j) {
        if (j != o_.agent && round.alive(j) && !inbox_[j].count({episode_, wanted})) return false;
      }
      return true;
    };
    DrainInbox();
    while (!all_here() && Clock::now() < deadline && !Stopped()) {
      zmq::pollitem_t item{inbox_socket_.handle(), 0, ZMQ_POLLIN, 0};
      const auto left = std::chrono::duration_cast<std::chrono::microseconds>(deadline - Clock::now());
      PollOrInterrupted(&item, 1, std::chrono::milliseconds(std::max<int64_t>(1, left.count() / 1000)));
      DrainInbox();
    }
    for (int j = 0; j < k_; ++j) {
      if (j == o_.agent || !round.alive(j)) continue;
      auto it = inbox_[j].find({episode_, wanted});
      if (it == inbox_[j].end()) {
        ++report_.lost;
      } else if (o_.drop_incoming > 0.0 && drop_rng_.Uniform() < o_.drop_incoming) {
        ++report_.dropped_injected;
      } else {
        symbols[j] = it->second;
      }
      // Everything up to the round read is consumed: what comes for it later is late.
      inbox_[j].erase(inbox_[j].begin(), inbox_[j].upper_bound({episode_, wanted}));
    }
    read_up_to_ = {episode_, wanted};
    env_.ReceiveFromPeers(symbols);
  }

  void DrainInbox() {
    zmq::message_t frame;
    while (inbox_socket_.recv(frame, zmq::recv_flags::dontwait)) {
      if (token_ == 0) {
        Hold(std::move(frame));
      } else {
        Accept(frame);
      }
    }
  }

  // Before the first FieldRound this agent cannot tell its team's frames from others (a peer's
  // first frame can arrive before the round that carries the token): it refuses now what no
  // team's frame can be, and holds the rest, the oldest pushed out (counted) when full. A peer
  // reaches this agent only from the first round of an episode it is in, so only round 1 is
  // plausible here.
  void Hold(zmq::message_t frame) {
    const uint32_t claimed_token =
        frame.size() == kPeerFrameBytes ? ReadTeamToken(static_cast<const uint8_t*>(frame.data())) : 0;
    const std::optional<PeerFrame> f = DecodeFromPeer(frame, claimed_token);
    if (!f) return;
    if (f->round != 1) {
      ++report_.refused["window"];
      return;
    }
    if (unverified_.size() >= kMaxUnverifiedFrames) {
      unverified_.pop_front();
      ++report_.evicted_unverified;
    }
    unverified_.push_back(std::move(frame));
  }

  // The frame decoded for team token `token`, or nullopt with the refusal counted by reason.
  // Under CURVE the sender byte must also be the agent whose key sent it (the ZAP handler's user
  // id is the client's public key, wire/curve.h), so one member cannot speak for another.
  std::optional<PeerFrame> DecodeFromPeer(const zmq::message_t& frame, uint32_t token) {
    auto decoded = DecodePeerFrame(frame.data(), frame.size(), o_.agent, k_, o_.spec.symbol_bound(), token);
    if (auto* reason = std::get_if<std::string>(&decoded)) {
      ++report_.refused[*reason];
      return std::nullopt;
    }
    const PeerFrame& f = std::get<PeerFrame>(decoded);
    if (zap_) {
      const char* key = zmq_msg_gets(frame.handle(), "User-Id");
      if (!key || o_.agent_public[static_cast<size_t>(f.sender)] != key) {
        ++report_.refused["forged_sender"];
        return std::nullopt;
      }
    }
    return f;
  }

  void Accept(const zmq::message_t& frame) {
    const std::optional<PeerFrame> decoded = DecodeFromPeer(frame, token_);
    if (!decoded) return;
    const PeerFrame& f = *decoded;
    const std::pair<uint32_t, uint32_t> key{f.episode, f.round};
    if (key <= read_up_to_ || f.episode < episode_ || (f.episode == episode_ && !in_episode_)) {
      ++report_.late;
      return;
    }
    // The plausible window: the field paces rounds, so a peer is at most one round ahead of
    // this agent in its episode (it may have begun round r + 1 before this agent heard of it),
    // and in a later episode only in its first round. Nothing outside can be a peer's.
    const bool current = f.episode == episode_;
    if (current ? f.round > round_ + 1 : f.round != 1) {
      ++report_.refused["window"];
      return;
    }
    auto& box = inbox_[f.sender];
    if (!box.emplace(key, f.symbol).second) {
      ++report_.refused["duplicate"];  // a peer sends one frame a round: the first is kept
      return;
    }
    ++report_.messages_received;
    size_t future = 0;
    for (auto it = box.rbegin(); it != box.rend() && it->first.first > episode_; ++it) ++future;
    for (; future > kMaxFutureEpisodeFrames; --future) {  // keep the nearest episodes' frames
      box.erase(std::prev(box.end()));
      ++report_.evicted_future;
    }
  }

  void SendToPeers(const FieldRound& round, int32_t symbol) {
    PeerFrame frame;
    frame.sender = o_.agent;
    frame.symbol = symbol;
    frame.round = round.round();
    frame.episode = round.episode();
    frame.team_token = token_;
    const auto bytes = EncodePeerFrame(frame);
    for (int j = 0; j < k_; ++j) {
      if (j == o_.agent || !round.alive(j) || !peers_[j]) continue;
      if (peers_[j]->send(zmq::buffer(bytes), zmq::send_flags::dontwait)) {
        ++report_.messages_sent;
        report_.bytes_sent += static_cast<int64_t>(bytes.size());
      }
    }
  }

  // Points peer j's socket at `endpoint`. An endpoint that cannot be connected to (the field
  // checks them, but this agent does not rely on it) leaves the peer unreachable, counted as
  // refused "peer_endpoint": its messages from this agent are lost, and nothing else changes.
  void Reconnect(int j, const std::string& endpoint) {
    peers_[j].reset();
    peer_endpoint_[j] = endpoint;
    if (endpoint.empty()) return;
    std::string problem = PeerEndpointProblem(endpoint);
    if (problem.empty()) {
      try {
        auto socket = std::make_unique<zmq::socket_t>(context_, zmq::socket_type::push);
        ConfigureFieldSocket(*socket);
        if (zap_) MakeCurveClient(*socket, o_.curve_secret, o_.agent_public[j]);
        socket->set(zmq::sockopt::sndhwm, 64);
        socket->connect(endpoint);
        peers_[j] = std::move(socket);
      } catch (const zmq::error_t& e) {
        problem = std::string("cannot be connected to: ") + e.what();
      }
    }
    if (!problem.empty()) {
      ++report_.refused["peer_endpoint"];
      spdlog::warn("agent {}: peer {}'s endpoint {} {}; it will not hear this agent", o_.agent, j, Quoted(endpoint),
                   problem);
    }
  }

  const AgentOptions& o_;
  TeamPolicy& policy_;
  int k_;
  VecEnv env_;
  zmq::context_t context_;
  std::unique_ptr<ZapHandler> zap_;  // CURVE only; before the sockets whose handshakes it answers
  zmq::socket_t field_, inbox_socket_;
  std::vector<std::unique_ptr<zmq::socket_t>> peers_;
  std::vector<std::string> peer_endpoint_;
  std::string endpoint_;
  // Per peer: symbols received, by (episode, round), not yet read.
  std::vector<std::map<std::pair<uint32_t, uint32_t>, int32_t>> inbox_;
  std::pair<uint32_t, uint32_t> read_up_to_{0, 0};
  std::vector<int32_t> actions_, declarations_;
  std::vector<FieldEnvelope> pending_;
  std::deque<zmq::message_t> unverified_;
  Rng drop_rng_;
  uint32_t token_ = 0;
  uint32_t episode_ = 0, round_ = 0;
  bool in_episode_ = false, stopped_ = false;
  int32_t own_symbol_ = kNoMessage;
  AgentReport report_;
};

}  // namespace

AgentReport RunAgent(const AgentOptions& options, TeamPolicy& policy) { return Agent(options, policy).Run(); }

}  // namespace marla
