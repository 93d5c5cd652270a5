#include "field/peer_endpoint.h"

namespace marla {
namespace {

bool IsHostChar(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '.' || c == '-' || c == '_';
}

bool IsIpv6Char(char c) {
  return (c >= 'a' && c <= 'f') || (c >= 'A' && c <= 'F') || (c >= '0' && c <= '9') || c == ':' || c == '.';
}

std::string TcpProblem(std::string_view rest) {
  const size_t colon = rest.rfind(':');
  if (colon == std::string_view::npos) return "has no port (want tcp://HOST:PORT)";
  const std::string_view host = rest.substr(0, colon), port = rest.substr(colon + 1);
  if (host.empty()) return "has no host (want tcp://HOST:PORT)";
  if (host.front() == '[') {
    if (host.size() < 3 || host.back() != ']') return "has an unclosed IPv6 address";
    for (char c : host.substr(1, host.size() - 2)) {
      if (!IsIpv6Char(c)) return "has a character an IPv6 address cannot hold";
    }
  } else {
    if (host.size() > 253) return "has a host name longer than 253 characters";
    for (char c : host) {
      if (!IsHostChar(c)) return "has a host with a character a name or address cannot hold (a wildcard?)";
    }
  }
  if (port.empty() || port.size() > 5) return "has no port number 1..65535";
  unsigned value = 0;
  for (char c : port) {
    if (c < '0' || c > '9') return "has a port that is not a number 1..65535 (a wildcard?)";
    value = value * 10 + static_cast<unsigned>(c - '0');
  }
  if (value < 1 || value > 65535) return "has a port outside 1..65535";
  return "";
}

}  // namespace

std::string PeerEndpointProblem(std::string_view endpoint) {
  if (endpoint.rfind("tcp://", 0) == 0) return TcpProblem(endpoint.substr(6));
  if (endpoint.rfind("ipc://", 0) == 0) {
    const std::string_view path = endpoint.substr(6);
    if (path.empty()) return "has an empty ipc:// path";
    if (path.size() > kMaxIpcPathBytes) {
      return "has an ipc:// path of " + std::to_string(path.size()) + " bytes (at most " +
             std::to_string(kMaxIpcPathBytes) + ")";
    }
    for (char c : path) {
      if (static_cast<unsigned char>(c) < 0x20 || c == 0x7F || c == '*') {
        return "has a control character or wildcard in its ipc:// path";
      }
    }
    return "";
  }
  return "is not tcp:// or ipc://";
}

}  // namespace marla
