#include "field/peer_frame.h"

#include <gtest/gtest.h>

#include <string>
#include <variant>

namespace marla {
namespace {

constexpr int kAgents = 3, kProcesses = 10;
constexpr int32_t kSymbols = 2 * kProcesses + 1;  // LAST_ACTION's alphabet
constexpr uint32_t kToken = 0x1234567;

std::string Refusal(const std::array<uint8_t, kPeerFrameBytes>& bytes, int self = 0, size_t size = kPeerFrameBytes) {
  const auto decoded = DecodePeerFrame(bytes.data(), size, self, kAgents, kSymbols, kToken);
  return std::holds_alternative<std::string>(decoded) ? std::get<std::string>(decoded) : "";
}

TEST(PeerFrameTest, RoundTripsEveryField) {
  const PeerFrame sent{2, 2 * kProcesses, 41, 123456, kToken};
  const auto bytes = EncodePeerFrame(sent);
  const auto decoded = DecodePeerFrame(bytes.data(), bytes.size(), 0, kAgents, kSymbols, kToken);
  ASSERT_TRUE(std::holds_alternative<PeerFrame>(decoded)) << std::get<std::string>(decoded);
  const PeerFrame& got = std::get<PeerFrame>(decoded);
  EXPECT_EQ(got.sender, 2);
  EXPECT_EQ(got.symbol, 2 * kProcesses);
  EXPECT_EQ(got.round, 41u);
  EXPECT_EQ(got.episode, 123456u);
}

TEST(PeerFrameTest, RefusesWhatIsNotAPeersMessage) {
  const PeerFrame good{1, 3, 2, 7, kToken};
  EXPECT_EQ(Refusal(EncodePeerFrame(good)), "");
  EXPECT_EQ(Refusal(EncodePeerFrame(good), 0, 15), "size");
  EXPECT_EQ(Refusal(EncodePeerFrame(good), /*self=*/1), "sender");  // a frame claiming to be from me
  PeerFrame other = good;
  other.team_token = kToken + 1;
  EXPECT_EQ(Refusal(EncodePeerFrame(other)), "team");
  other = good;
  other.sender = kAgents;
  EXPECT_EQ(Refusal(EncodePeerFrame(other)), "sender");
  other = good;
  other.symbol = 2 * kProcesses + 1;
  EXPECT_EQ(Refusal(EncodePeerFrame(other)), "symbol");
  other = good;
  other.round = 0;
  EXPECT_EQ(Refusal(EncodePeerFrame(other)), "round");
  auto bytes = EncodePeerFrame(good);
  bytes[0] = 2;
  EXPECT_EQ(Refusal(bytes), "version");
}

}  // namespace
}  // namespace marla
