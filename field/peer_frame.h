// PeerFrame: one agent's message of one round to one peer, as it travels between marla-agent
// processes. The scheme's message is one symbol below EnvSpec::symbol_bound() (VecEnv::message_symbol:
// sampled i, with its bin under QUANTIZED_EVIDENCE; declared d; declared "not mine"), and the
// bits the scheme counts for it (EnvSpec::message_bits); the frame adds what a receiver
// needs to place it and to refuse what is not its team's: 16 bytes, little-endian,
//   [0] version (1)  [1] sender agent  [2..3] symbol  [4..7] round  [8..11] episode
//   [12..15] team token (from the field; a process outside the team does not know it).
// DecodePeerFrame refuses anything else with a reason, so garbage is counted, never a crash.
#ifndef MARLA_FIELD_PEER_FRAME_H_
#define MARLA_FIELD_PEER_FRAME_H_

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <variant>

namespace marla {

inline constexpr size_t kPeerFrameBytes = 16;
inline constexpr uint8_t kPeerFrameVersion = 1;

struct PeerFrame {
  int sender = 0;
  int32_t symbol = 0;
  uint32_t round = 0;
  uint32_t episode = 0;
  uint32_t team_token = 0;
};

std::array<uint8_t, kPeerFrameBytes> EncodePeerFrame(const PeerFrame& frame);

// The team token of a kPeerFrameBytes frame, unchecked.
uint32_t ReadTeamToken(const uint8_t* frame);

// What a receiver (agent `self` of a K-agent team whose scheme's symbols are 0 .. symbol_bound - 1,
// team token `token`) makes of received bytes: the frame, or why it is refused ("size",
// "version", "team", "sender", "symbol").
std::variant<PeerFrame, std::string> DecodePeerFrame(const void* data, size_t size, int self, int num_agents,
                                                     int32_t symbol_bound, uint32_t token);

}  // namespace marla

#endif  // MARLA_FIELD_PEER_FRAME_H_
