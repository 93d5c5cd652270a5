// A peer endpoint that came off the network (an AgentHello, a FieldRound) or from the command
// line (--advertise), checked before any socket is pointed at it.
#ifndef MARLA_FIELD_PEER_ENDPOINT_H_
#define MARLA_FIELD_PEER_ENDPOINT_H_

#include <cstddef>
#include <string>
#include <string_view>

namespace marla {

// The longest ipc:// path a Unix socket address holds (sun_path is 108 bytes with its NUL).
inline constexpr size_t kMaxIpcPathBytes = 107;

// Why `endpoint` cannot be a peer's endpoint, or "" when it can. Accepted: tcp://HOST:PORT with
// HOST a name or IPv4 address ([A-Za-z0-9.-_], at most 253 characters) or a bracketed IPv6
// address, and PORT a number 1..65535; ipc://PATH with a non-empty PATH of at most
// kMaxIpcPathBytes bytes and no control characters. Everything ZeroMQ would refuse at connect
// (no port, a wildcard, a source address "a;b", a path too long) is refused here, by name.
std::string PeerEndpointProblem(std::string_view endpoint);

}  // namespace marla

#endif  // MARLA_FIELD_PEER_ENDPOINT_H_
