#include "field/field_wire.h"

#include <cerrno>

#include "wire/wire.h"

namespace marla {

std::string Serialize(AgentEnvelope envelope) {
  envelope.set_protocol_version(kFieldProtocolVersion);
  return envelope.SerializeAsString();
}

std::string Serialize(FieldEnvelope envelope) {
  envelope.set_protocol_version(kFieldProtocolVersion);
  return envelope.SerializeAsString();
}

std::optional<AgentEnvelope> ParseAgentEnvelope(const zmq::message_t& frame) {
  AgentEnvelope envelope;
  if (frame.size() == 0 || !envelope.ParseFromArray(frame.data(), static_cast<int>(frame.size()))) return std::nullopt;
  if (envelope.protocol_version() != kFieldProtocolVersion) return std::nullopt;
  return envelope;
}

std::optional<FieldEnvelope> ParseFieldEnvelope(const zmq::message_t& frame) {
  FieldEnvelope envelope;
  if (frame.size() == 0 || !envelope.ParseFromArray(frame.data(), static_cast<int>(frame.size()))) return std::nullopt;
  if (envelope.protocol_version() != kFieldProtocolVersion) return std::nullopt;
  return envelope;
}

int PollOrInterrupted(zmq::pollitem_t* items, int count, std::chrono::milliseconds timeout) {
  try {
    return zmq::poll(items, static_cast<size_t>(count), timeout);
  } catch (const zmq::error_t& e) {
    if (e.num() != EINTR) throw;
    return 0;
  }
}

void ConfigureFieldSocket(zmq::socket_t& socket) {
  ConfigureSocket(socket, 1000, 1000);
  socket.set(zmq::sockopt::maxmsgsize, kMaxFieldFrameBytes);
}

}  // namespace marla
