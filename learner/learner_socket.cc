#include "learner/learner_socket.h"

#include <chrono>
#include <cstring>
#include <utility>

#include "env/config.h"
#include "learner/learner_server.h"
#include "wire/wire.h"

namespace marla {

LearnerSocket::LearnerSocket(std::string bind, std::string curve_secret, std::set<std::string> allowed_keys,
                             bool insecure_bind_all)
    : bind_(std::move(bind)),
      curve_secret_(std::move(curve_secret)),
      allowed_keys_(std::move(allowed_keys)),
      insecure_bind_all_(insecure_bind_all),
      socket_(context_, zmq::socket_type::router) {}

LearnerSocket::~LearnerSocket() = default;

std::string LearnerSocket::Bind() {
  ConfigureSocket(socket_, 10000, 10000);
  socket_.set(zmq::sockopt::router_mandatory, 1);
  if (curve()) {
    // The ZAP handler lives in this socket's context and domain enforcement is on, so the
    // learner fails closed; both must be in place before bind.
    zap_ = std::make_unique<ZapHandler>(context_, allowed_keys_);
    MakeCurveServer(socket_, curve_secret_);
  } else if (!IsLocalEndpoint(bind_) && !insecure_bind_all_) {
    throw ConfigError("refusing to listen on " + bind_ +
                      " without CURVE keys: give --curve-secret and --allow (see marla keygen), bind "
                      "tcp://127.0.0.1:PORT, or pass --insecure-bind-all on a trusted network");
  }
  // Handshake failures (a plaintext client, a wrong server key, a refused key) are counted.
  zmq_socket_monitor(
      socket_.handle(), "inproc://marla-learner-monitor",
      ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL | ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL | ZMQ_EVENT_HANDSHAKE_FAILED_AUTH);
  monitoring_ = true;
  monitor_.set(zmq::sockopt::linger, 0);
  monitor_.connect("inproc://marla-learner-monitor");
  try {
    socket_.bind(bind_);
  } catch (const zmq::error_t& e) {
    throw ListenError("cannot listen on " + bind_ + ": " + e.what());
  }
  return socket_.get(zmq::sockopt::last_endpoint);
}

void LearnerSocket::Poll(int ms) {
  zmq::pollitem_t item{socket_.handle(), 0, ZMQ_POLLIN, 0};
  try {
    zmq::poll(&item, 1, std::chrono::milliseconds(ms));
  } catch (const zmq::error_t& e) {
    if (e.num() != EINTR) throw;  // a signal: the loop looks at the stop flag
  }
}

std::optional<ReceivedMessage> LearnerSocket::Receive() {
  zmq::message_t routing;
  if (!socket_.recv(routing, zmq::recv_flags::dontwait)) return std::nullopt;
  ReceivedMessage message;
  while (socket_.get(zmq::sockopt::rcvmore)) {
    message.frames.emplace_back();
    if (!socket_.recv(message.frames.back(), zmq::recv_flags::dontwait)) break;
  }
  message.routing_id = routing.to_string();
  for (const auto& f : message.frames) message.bytes += f.size();
  return message;
}

bool LearnerSocket::Send(const std::string& routing_id, const LearnerEnvelope& envelope) {
  const std::string bytes = Serialize(envelope);
  try {
    if (!socket_.send(zmq::buffer(routing_id), zmq::send_flags::sndmore | zmq::send_flags::dontwait)) {
      ++send_failures_;
      return false;
    }
    socket_.send(zmq::buffer(bytes), zmq::send_flags::dontwait);
    return true;
  } catch (const zmq::error_t&) {  // EHOSTUNREACH: the peer is gone (ROUTER_MANDATORY)
    ++send_failures_;
    return false;
  }
}

std::vector<HandshakeFailure> LearnerSocket::DrainHandshakeFailures() {
  std::vector<HandshakeFailure> failures;
  for (int i = 0; i < 1000; ++i) {
    zmq::message_t event, address;
    if (!monitor_.recv(event, zmq::recv_flags::dontwait)) break;
    if (monitor_.get(zmq::sockopt::rcvmore)) (void)monitor_.recv(address, zmq::recv_flags::dontwait);
    uint16_t id = 0;
    if (event.size() >= sizeof id) std::memcpy(&id, event.data(), sizeof id);
    failures.push_back({address.to_string(), id == ZMQ_EVENT_HANDSHAKE_FAILED_AUTH});
  }
  return failures;
}

void LearnerSocket::Close() {
  if (monitoring_) zmq_socket_monitor(socket_.handle(), nullptr, 0);
  monitoring_ = false;
  monitor_.close();
  socket_.close();  // linger is bounded (ConfigureSocket), so this never hangs on a dead worker
}

}  // namespace marla
