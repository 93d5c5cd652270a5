#include "field/peer_frame.h"

namespace marla {
namespace {

void Put(uint8_t* out, uint64_t value, int bytes) {
  for (int b = 0; b < bytes; ++b) out[b] = static_cast<uint8_t>(value >> (8 * b));
}

uint64_t Get(const uint8_t* in, int bytes) {
  uint64_t value = 0;
  for (int b = 0; b < bytes; ++b) value |= static_cast<uint64_t>(in[b]) << (8 * b);
  return value;
}

}  // namespace

std::array<uint8_t, kPeerFrameBytes> EncodePeerFrame(const PeerFrame& frame) {
  std::array<uint8_t, kPeerFrameBytes> out{};
  out[0] = kPeerFrameVersion;
  out[1] = static_cast<uint8_t>(frame.sender);
  Put(&out[2], static_cast<uint16_t>(frame.symbol), 2);
  Put(&out[4], frame.round, 4);
  Put(&out[8], frame.episode, 4);
  Put(&out[12], frame.team_token, 4);
  return out;
}

uint32_t ReadTeamToken(const uint8_t* frame) { return static_cast<uint32_t>(Get(&frame[12], 4)); }

std::variant<PeerFrame, std::string> DecodePeerFrame(const void* data, size_t size, int self, int num_agents,
                                                     int32_t symbol_bound, uint32_t token) {
  if (size != kPeerFrameBytes) return std::string("size");
  const auto* in = static_cast<const uint8_t*>(data);
  if (in[0] != kPeerFrameVersion) return std::string("version");
  PeerFrame frame;
  frame.team_token = static_cast<uint32_t>(Get(&in[12], 4));
  if (frame.team_token != token) return std::string("team");
  frame.sender = in[1];
  if (frame.sender >= num_agents || frame.sender == self) return std::string("sender");
  frame.symbol = static_cast<int32_t>(Get(&in[2], 2));
  if (frame.symbol >= symbol_bound) return std::string("symbol");
  frame.round = static_cast<uint32_t>(Get(&in[4], 4));
  frame.episode = static_cast<uint32_t>(Get(&in[8], 4));
  if (frame.round == 0) return std::string("round");
  return frame;
}

}  // namespace marla
