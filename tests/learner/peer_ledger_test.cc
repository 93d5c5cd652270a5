#include "learner/peer_ledger.h"

#include <gtest/gtest.h>

namespace marla {
namespace {

using Clock = PeerLedger::Clock;
using std::chrono::milliseconds;

TEST(PeerLedgerTest, AnHonestPeerIsNeverLimitedHoweverManyMessagesItSends) {
  PeerLedger ledger(10);
  const auto t0 = Clock::now();
  for (int i = 0; i < 100000; ++i) ASSERT_TRUE(ledger.Admit("w", 100, t0));
  EXPECT_EQ(ledger.rate_limited(), 0u);
  const auto worst = ledger.Worst(1);
  ASSERT_EQ(worst.size(), 1u);
  EXPECT_EQ(worst[0].messages, 100000u);
  EXPECT_EQ(worst[0].bytes, 10000000u);
}

TEST(PeerLedgerTest, APeerOverItsRejectionBudgetIsQuarantinedUntilATokenRefills) {
  PeerLedger ledger(10);
  const auto t0 = Clock::now();
  bool is_new = false;
  for (int i = 0; i < 10; ++i) {
    ASSERT_TRUE(ledger.Admit("bad", 1, t0, &is_new)) << "message " << i;
    EXPECT_EQ(is_new, i == 0);
    ledger.CountRejected("bad");
  }
  EXPECT_FALSE(ledger.Admit("bad", 1, t0));
  EXPECT_FALSE(ledger.Admit("bad", 1, t0 + milliseconds(50)));  // half a token
  EXPECT_TRUE(ledger.Admit("good", 1, t0 + milliseconds(50)));  // others are unaffected
  EXPECT_TRUE(ledger.Admit("bad", 1, t0 + milliseconds(110)));  // one token refilled
  ledger.CountRejected("bad");
  EXPECT_FALSE(ledger.Admit("bad", 1, t0 + milliseconds(120)));
  EXPECT_EQ(ledger.rate_limited(), 3u);
  const auto worst = ledger.Worst(2);
  ASSERT_EQ(worst.size(), 2u);
  EXPECT_EQ(worst[0].routing_id, "bad");
  EXPECT_EQ(worst[0].rejected, 11u);
  EXPECT_EQ(worst[0].rate_limited, 3u);
  EXPECT_EQ(worst[1].routing_id, "good");
  // Banked tokens are capped at one second's worth: a long quiet spell buys no bigger burst.
  int admitted = 0;
  const auto later = t0 + std::chrono::seconds(60);
  for (int i = 0; i < 100; ++i) {
    if (!ledger.Admit("bad", 1, later)) break;
    ledger.CountRejected("bad");
    ++admitted;
  }
  EXPECT_EQ(admitted, 10);
}

TEST(PeerLedgerTest, MemoryIsBoundedAndTheLeastRecentlySeenPeerIsForgotten) {
  PeerLedger ledger(10, 3);
  const auto t0 = Clock::now();
  ledger.Admit("a", 1, t0);
  ledger.Admit("b", 1, t0 + milliseconds(1));
  ledger.Admit("c", 1, t0 + milliseconds(2));
  ledger.Admit("a", 1, t0 + milliseconds(3));  // a is now newer than b
  ledger.SetAddress("a", "10.0.0.1");
  bool is_new = false;
  ledger.Admit("d", 1, t0 + milliseconds(4), &is_new);
  EXPECT_TRUE(is_new);
  EXPECT_EQ(ledger.size(), 3u);
  ledger.Admit("b", 1, t0 + milliseconds(5), &is_new);
  EXPECT_TRUE(is_new) << "b should have been forgotten";
  ledger.Admit("a", 1, t0 + milliseconds(6), &is_new);
  EXPECT_FALSE(is_new);
  for (const auto& p : ledger.Worst(10)) {
    if (p.routing_id == "a") {
      EXPECT_EQ(p.address, "10.0.0.1");
    }
  }
}

}  // namespace
}  // namespace marla
