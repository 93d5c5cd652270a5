// SessionTable without sockets: time is a value the test passes, so timeouts, straggler grants
// and lost grants are checked at exact instants.
#include "learner/session_table.h"

#include <gtest/gtest.h>

#include <map>
#include <string>

namespace marla {
namespace {

using std::chrono::milliseconds;

const SessionClock::time_point kStart{};

RuntimeConfig Runtime(RuntimeConfig::Mode mode) {
  RuntimeConfig runtime;
  runtime.set_mode(mode);
  runtime.set_heartbeat_ms(100);
  runtime.set_worker_timeout_ms(1000);
  runtime.set_straggler_ms(500);
  runtime.set_max_policy_lag(2);
  return runtime;
}

constexpr int64_t kBatch = 1000, kEpisodeSteps = 10;

struct Table {
  explicit Table(RuntimeConfig::Mode mode, uint64_t seed = 1) : table(Runtime(mode), kBatch, 4, kEpisodeSteps, seed) {}

  uint64_t Join(const std::string& routing, SessionClock::time_point now = kStart, uint64_t version = 0) {
    Session s = table.Open(routing, "w-" + routing, "peer", 7, 0, version, now);
    const uint64_t id = s.id;
    table.Insert(std::move(s));
    return id;
  }

  // Offers grants; returns steps granted by routing id (only delivered ones count).
  std::map<std::string, int64_t> Grant(uint64_t version, int64_t pending, SessionClock::time_point now,
                                       bool deliver = true) {
    std::map<std::string, int64_t> sent;
    table.Grant(version, pending, now, [&](const Session& s, int64_t steps, bool with_weights) {
      sent[s.routing_id] = steps;
      last_with_weights = with_weights;
      return deliver;
    });
    return sent;
  }

  SessionTable table;
  bool last_with_weights = false;
};

TEST(SessionTableTest, SyncGrantsExactlyTheStepsTheBatchNeeds) {
  Table t(RuntimeConfig::SYNC);
  t.Join("a");
  t.Join("b");
  const auto first = t.Grant(0, 0, kStart);
  ASSERT_EQ(first.size(), 2u);
  EXPECT_EQ(first.at("a") + first.at("b"), kBatch);  // split between the two, nothing more
  EXPECT_TRUE(t.Grant(0, 0, kStart).empty());        // nobody asks again while they hold grants
}

TEST(SessionTableTest, SyncWaitsForAFullyGrantedBatchUntilTheStragglerTime) {
  Table t(RuntimeConfig::SYNC);
  t.Join("a");
  EXPECT_EQ(t.Grant(0, 0, kStart).at("a"), kBatch);
  const uint64_t idle = t.Join("b", kStart + milliseconds(10));
  EXPECT_TRUE(t.Grant(0, 0, kStart + milliseconds(500)).empty()) << "the batch is granted: wait for it";
  const auto late = t.Grant(0, 0, kStart + milliseconds(501));
  ASSERT_EQ(late.count("b"), 1u) << "a grant older than straggler_ms lets idle workers take extra work";
  EXPECT_EQ(t.table.Find(idle)->granted, late.at("b"));
}

TEST(SessionTableTest, ACompleteSyncBatchWaitsUpToTheStragglerTimeForTheGrantsStillOut) {
  Table t(RuntimeConfig::SYNC);
  const uint64_t fast = t.Join("fast"), slow = t.Join("slow");
  ASSERT_EQ(t.Grant(0, 0, kStart).size(), 2u);
  int64_t max_steps = 0;
  ASSERT_EQ(t.table.AdmitBatch(*t.table.Find(fast), 1, &max_steps), BatchAdmission::kAccepted);
  // The fast worker's batch completes it (complete episodes overshoot the grant) at 100 ms.
  const auto complete = kStart + milliseconds(100);
  EXPECT_TRUE(t.table.AwaitsGrant(0, complete, complete)) << "the slow worker's batch belongs in this update";
  EXPECT_TRUE(t.table.AwaitsGrant(0, complete, complete + milliseconds(500)));
  EXPECT_FALSE(t.table.AwaitsGrant(0, complete, complete + milliseconds(501))) << "a dead worker holds it no longer";
  EXPECT_FALSE(t.table.AwaitsGrant(1, complete, complete)) << "a grant of another version is not this update's";
  // No straggler grant once the batch is complete: it would only delay the update.
  EXPECT_TRUE(t.Grant(0, kBatch, kStart + milliseconds(900)).empty());
  ASSERT_EQ(t.table.AdmitBatch(*t.table.Find(slow), 1, &max_steps), BatchAdmission::kAccepted);
  EXPECT_FALSE(t.table.AwaitsGrant(0, complete, complete)) << "every grant is in";
}

TEST(SessionTableTest, AsyncNeverAwaitsAGrant) {
  Table t(RuntimeConfig::ASYNC);
  t.Join("a");
  ASSERT_EQ(t.Grant(0, 0, kStart).size(), 1u);
  EXPECT_FALSE(t.table.AwaitsGrant(0, kStart, kStart));
}

TEST(SessionTableTest, OnlyDeliveredGrantsAreOutstanding) {
  Table t(RuntimeConfig::SYNC);
  const uint64_t a = t.Join("a");
  EXPECT_EQ(t.Grant(0, 0, kStart, /*deliver=*/false).size(), 1u);
  EXPECT_EQ(t.table.Find(a)->granted, 0);
  EXPECT_FALSE(t.table.Find(a)->wants_grant) << "a heartbeat asks again";
  t.table.Heartbeat(*t.table.Find(a), 0, kStart + milliseconds(50));
  EXPECT_EQ(t.Grant(0, 0, kStart + milliseconds(50)).at("a"), kBatch);
}

TEST(SessionTableTest, AHeartbeatAfterTwoPeriodsMeansTheGrantWasLost) {
  Table t(RuntimeConfig::SYNC);
  const uint64_t a = t.Join("a");
  t.Grant(0, 0, kStart);
  Session& s = *t.table.Find(a);
  t.table.Heartbeat(s, 0, kStart + milliseconds(200));
  EXPECT_GT(s.granted, 0) << "two heartbeat periods: the grant may still be in flight";
  t.table.Heartbeat(s, 0, kStart + milliseconds(201));
  EXPECT_EQ(s.granted, 0);
  EXPECT_TRUE(s.wants_grant);
}

TEST(SessionTableTest, GrantsCarryWeightsOnlyToWorkersThatLackThem) {
  Table t(RuntimeConfig::ASYNC);
  const uint64_t a = t.Join("a", kStart, 3);
  t.Grant(3, 0, kStart);
  EXPECT_FALSE(t.last_with_weights) << "it got version 3 with its Assignment";
  int64_t max_steps = 0;
  ASSERT_EQ(t.table.AdmitBatch(*t.table.Find(a), 1, &max_steps), BatchAdmission::kAccepted);
  t.Grant(4, 0, kStart);
  EXPECT_TRUE(t.last_with_weights);
  EXPECT_EQ(t.table.Find(a)->weights_version, 4u);
}

TEST(SessionTableTest, ABatchAnswersOneGrantOnceAndInOrder) {
  Table t(RuntimeConfig::ASYNC);
  const uint64_t a = t.Join("a");
  Session& s = *t.table.Find(a);
  int64_t max_steps = 0;
  EXPECT_EQ(t.table.AdmitBatch(s, 1, &max_steps), BatchAdmission::kNoGrant);
  t.Grant(0, 0, kStart);
  const int64_t granted = s.granted;
  EXPECT_EQ(t.table.AdmitBatch(s, 1, &max_steps), BatchAdmission::kDuplicate);
  ASSERT_EQ(t.table.AdmitBatch(s, 2, &max_steps), BatchAdmission::kAccepted);
  EXPECT_EQ(max_steps, granted + 4 * kEpisodeSteps) << "the grant plus one episode in flight per environment";
  EXPECT_EQ(s.granted, 0);
  EXPECT_EQ(t.table.AdmitBatch(s, 3, &max_steps), BatchAdmission::kNoGrant) << "the grant was met";
}

TEST(SessionTableTest, StalenessIsZeroVersionsInSyncAndMaxPolicyLagInAsync) {
  Table sync(RuntimeConfig::SYNC), async(RuntimeConfig::ASYNC);
  EXPECT_FALSE(sync.table.IsStale(5, 5));
  EXPECT_TRUE(sync.table.IsStale(5, 4));
  EXPECT_FALSE(async.table.IsStale(5, 3));
  EXPECT_TRUE(async.table.IsStale(5, 2));
}

TEST(SessionTableTest, ASilentSessionIsDroppedAfterTheTimeoutAndItsGrantGivenAway) {
  Table t(RuntimeConfig::SYNC);
  const uint64_t a = t.Join("a");
  const uint64_t b = t.Join("b");
  t.Grant(0, 0, kStart);
  t.table.Touch(*t.table.Find(b), "b", kStart + milliseconds(900));
  EXPECT_TRUE(t.table.DropSilent(kStart + milliseconds(1000)).empty()) << "silent for exactly the timeout";
  const auto dropped = t.table.DropSilent(kStart + milliseconds(1001));
  ASSERT_EQ(dropped.size(), 1u);
  EXPECT_EQ(dropped[0].id, a);
  EXPECT_EQ(t.table.Find(a), nullptr);
  EXPECT_EQ(t.table.departed().size(), 1u);
  int64_t max_steps = 0;
  ASSERT_EQ(t.table.AdmitBatch(*t.table.Find(b), 1, &max_steps), BatchAdmission::kAccepted);
  EXPECT_EQ(t.Grant(0, 0, kStart + milliseconds(1001)).at("b"), kBatch) << "b now gets the whole batch";
}

TEST(SessionTableTest, AReconnectedWorkerKeepsItsSessionUnderANewRoutingId) {
  Table t(RuntimeConfig::SYNC);
  const uint64_t a = t.Join("a");
  t.table.Touch(*t.table.Find(a), "a2", kStart + milliseconds(5));
  EXPECT_EQ(t.table.FindByRouting("a"), nullptr);
  ASSERT_NE(t.table.FindByRouting("a2"), nullptr);
  EXPECT_EQ(t.table.FindByRouting("a2")->id, a);
}

TEST(SessionTableTest, ASecondHelloOnAConnectionReplacesItsSession) {
  Table t(RuntimeConfig::SYNC);
  const uint64_t first = t.Join("a");
  const uint64_t second = t.Join("a");
  EXPECT_NE(first, second);
  EXPECT_EQ(t.table.Find(first), nullptr);
  EXPECT_EQ(t.table.size(), 1u);
}

TEST(SessionTableTest, ARestartedLearnerKnowsNoOldSessionAndTheWorkerRejoins) {
  Table before(RuntimeConfig::SYNC, 1);
  const uint64_t old_id = before.Join("a");
  Table after(RuntimeConfig::SYNC, 2);  // a new process: a new table, other ids
  EXPECT_EQ(after.table.Find(old_id), nullptr) << "the socket loop answers this with Refusal{rejoin}";
  const uint64_t rejoined = after.Join("a", kStart + milliseconds(3000), 9);
  ASSERT_NE(after.table.Find(rejoined), nullptr);
  EXPECT_EQ(after.table.Find(rejoined)->joined_version, 9u);
  EXPECT_EQ(after.Grant(9, 0, kStart + milliseconds(3000)).at("a"), kBatch);
}

}  // namespace
}  // namespace marla
