// LearnerSocket: marla-learner's one ROUTER socket and what ZeroMQ tells about it. It binds
// (CURVE with a ZAP allow-list, or plaintext on loopback only unless insecure_bind_all), never
// blocks on a send (a full or vanished peer is a counted send failure), receives one message
// at a time as routing id + body frames, and reports failed handshakes from a socket monitor.
// What the messages mean is the socket loop's (learner/learner_server.cc).
#ifndef MARLA_LEARNER_LEARNER_SOCKET_H_
#define MARLA_LEARNER_LEARNER_SOCKET_H_

#include <cstdint>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <vector>
#include <zmq.hpp>

#include "marla/wire.pb.h"
#include "wire/curve.h"

namespace marla {

struct ReceivedMessage {
  std::string routing_id;
  std::vector<zmq::message_t> frames;  // the body frames (one for a well-formed message)
  size_t bytes = 0;                    // of all body frames
};

struct HandshakeFailure {
  std::string address;
  bool refused_key = false;  // the key is not on the allow-list (else: plaintext or wrong key)
};

class LearnerSocket {
 public:
  // `curve_secret` empty: plaintext, and `bind` must be a loopback endpoint unless
  // `insecure_bind_all`.
  LearnerSocket(std::string bind, std::string curve_secret, std::set<std::string> allowed_keys, bool insecure_bind_all);
  ~LearnerSocket();

  // Binds and returns the resolved endpoint (port 0 → the real port). Throws ConfigError for a
  // non-loopback plaintext endpoint, ListenError when the endpoint cannot be bound.
  std::string Bind();
  // Waits up to `ms` for a message; a signal (EINTR) ends the wait early.
  void Poll(int ms);
  std::optional<ReceivedMessage> Receive();
  // Queues one envelope without blocking; false (and counted) when ZeroMQ could not.
  bool Send(const std::string& routing_id, const LearnerEnvelope& envelope);
  std::vector<HandshakeFailure> DrainHandshakeFailures();
  void Close();

  bool curve() const { return !curve_secret_.empty(); }
  uint64_t send_failures() const { return send_failures_; }
  uint64_t zap_admitted() const { return zap_ ? zap_->admitted() : 0; }
  uint64_t zap_refused() const { return zap_ ? zap_->refused() : 0; }

 private:
  std::string bind_, curve_secret_;
  std::set<std::string> allowed_keys_;
  bool insecure_bind_all_;
  zmq::context_t context_{1};
  zmq::socket_t socket_;
  zmq::socket_t monitor_{context_, zmq::socket_type::pair};
  std::unique_ptr<ZapHandler> zap_;  // declared after the sockets' context: stopped before it
  uint64_t send_failures_ = 0;
  bool monitoring_ = false;
};

}  // namespace marla

#endif  // MARLA_LEARNER_LEARNER_SOCKET_H_
