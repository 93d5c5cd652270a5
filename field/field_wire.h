// The field <-> agent wire (proto/marla/field.proto): serialisation with the protocol version,
// and parsing that refuses, with a reason, anything a receiver must not act on.
#ifndef MARLA_FIELD_FIELD_WIRE_H_
#define MARLA_FIELD_FIELD_WIRE_H_

#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <zmq.hpp>

#include "marla/field.pb.h"

namespace marla {

inline constexpr uint32_t kFieldProtocolVersion = 1;
// The largest field <-> agent frame either side accepts (a FieldRound of K endpoints is far
// smaller).
inline constexpr int64_t kMaxFieldFrameBytes = 64 * 1024;

std::string Serialize(AgentEnvelope envelope);
std::string Serialize(FieldEnvelope envelope);
// The envelope, or nullopt when the bytes do not parse or carry another protocol version.
std::optional<AgentEnvelope> ParseAgentEnvelope(const zmq::message_t& frame);
std::optional<FieldEnvelope> ParseFieldEnvelope(const zmq::message_t& frame);

// zmq::poll that returns 0 (nothing ready) when a signal interrupts it: the caller's loop then
// looks at its stop flag.
int PollOrInterrupted(zmq::pollitem_t* items, int count, std::chrono::milliseconds timeout);

// ConfigureSocket (wire/wire.h) with the field's frame limit; call before bind/connect.
void ConfigureFieldSocket(zmq::socket_t& socket);

}  // namespace marla

#endif  // MARLA_FIELD_FIELD_WIRE_H_
