// SessionTable: the learner's worker sessions and its grant policy, with no sockets and no
// clock of its own: every call that needs the time takes `now`, so tests drive time explicitly.
//
// A session is learner-issued (a random 64-bit id) and lives as long as this table: a learner
// that restarts has a new, empty table, so a worker's old session is unknown there and the
// socket loop answers it with Refusal{rejoin}. At most one grant per session is outstanding.
// The grant policy (ARCHITECTURE.md, "Flow control by grants"):
//  - SYNC grants exactly the steps the next batch still needs at the current policy version;
//    once the batch is fully granted, idle workers get more only when the oldest outstanding
//    grant is older than runtime.straggler_ms and the batch is not yet complete, and only data
//    of the current version is trained. Once the batch is complete, the update still waits up
//    to straggler_ms for every grant out at its version (AwaitsGrant): the last batch to
//    arrive is the one whose episodes ran longest, and dropping it as stale would bias
//    training towards short episodes. So a slow worker's batch is trained on, and a dead one
//    holds an update up for at most about twice straggler_ms;
//  - ASYNC grants whenever a worker asks and accepts data up to runtime.max_policy_lag versions
//    old;
//  - a session silent for runtime.worker_timeout_ms is dropped (its grant goes to others); an
//    idle worker whose grant is older than two heartbeats lost it and is granted again.
#ifndef MARLA_LEARNER_SESSION_TABLE_H_
#define MARLA_LEARNER_SESSION_TABLE_H_

#include <chrono>
#include <cstdint>
#include <deque>
#include <functional>
#include <random>
#include <string>
#include <unordered_map>
#include <vector>

#include "marla/config.pb.h"

namespace marla {

using SessionClock = std::chrono::steady_clock;

struct Session {
  uint64_t id = 0;
  std::string routing_id, name, peer;
  uint64_t incarnation = 0;
  SessionClock::time_point joined, last_seen, grant_time;
  uint64_t last_sequence = 0;
  int64_t granted = 0;  // outstanding agent-steps of the current grant (0: none)
  uint64_t grant_version = 0;
  uint64_t weights_version = 0;  // the newest weights this worker was sent
  bool wants_grant = true;
  uint64_t accepted_batches = 0, accepted_steps = 0, joined_version = 0;
  int num_envs = 0;          // episodes the worker steps together (its Hello, or ppo.rollout_envs)
  uint64_t stream_seed = 0;  // its Assignment's, for a repeat of the Hello that opened it
};

// Whether a batch may be checked further, as far as its session's bookkeeping says.
enum class BatchAdmission { kAccepted, kDuplicate, kNoGrant };

class SessionTable {
 public:
  static constexpr size_t kMaxSessions = 4096;

  // `runtime` must come from ValidatedRuntimeConfig. `batch_steps`: ppo.batch_steps;
  // `default_envs`: ppo.rollout_envs, for a Hello that names none; `episode_steps`: the most
  // agent-steps one episode can have (num_agents × (horizon + 1)).
  SessionTable(const RuntimeConfig& runtime, int64_t batch_steps, int default_envs, int64_t episode_steps,
               uint64_t id_seed);

  // A new session for a Hello on `routing_id`, not yet in the table (Insert it once its
  // Assignment was sent). A session already open on that connection is closed first.
  Session Open(const std::string& routing_id, const std::string& name, const std::string& peer, uint64_t incarnation,
               int num_envs, uint64_t policy_version, SessionClock::time_point now);
  void Insert(Session session);
  // Closes a session; its figures stay in departed() (the newest 256).
  void Depart(uint64_t id);

  Session* Find(uint64_t id);
  const Session* FindByRouting(const std::string& routing_id) const;
  // A message of `session` came in on `routing_id` at `now`: a reconnected worker has a new
  // routing id, and the session token is what identifies it.
  void Touch(Session& session, const std::string& routing_id, SessionClock::time_point now);
  // The worker holds weights `weights_version` and is idle: if we think it holds a grant older
  // than two heartbeats, that grant was lost and it is granted again.
  void Heartbeat(Session& session, uint64_t weights_version, SessionClock::time_point now);
  // Drops the sessions silent for over worker_timeout_ms at `now` and returns them.
  std::vector<Session> DropSilent(SessionClock::time_point now);

  // Agent-steps a batch answering the session's grant may hold: the grant, plus the episodes
  // that were in flight when it was met (each of its environments finishes one).
  int64_t MaxSteps(const Session& session) const;
  // A batch with this sequence arrived: refuses a replayed sequence or one without a grant;
  // otherwise the grant is met (cleared, the worker asks again) and `*max_steps` says how many
  // agent-steps it may hold.
  BatchAdmission AdmitBatch(Session& session, uint64_t sequence, int64_t* max_steps);
  // The session answered its grant with something unusable: the grant goes to whoever asks next.
  void EndGrant(Session& session);

  // SYNC: whether the update of `version`, whose batch has been complete since
  // `batch_complete`, should wait at `now`: some session still holds a grant of that version
  // (its batch belongs in the update) and straggler_ms have not passed. Always false in ASYNC.
  bool AwaitsGrant(uint64_t version, SessionClock::time_point batch_complete, SessionClock::time_point now) const;

  // Versions a batch may lag the current policy: 0 in SYNC, max_policy_lag in ASYNC.
  uint64_t MaxLag() const;
  bool IsStale(uint64_t current_version, uint64_t batch_version) const {
    return current_version - batch_version > MaxLag();
  }

  // Offers grants at policy `version` to the sessions that want one, with `pending_steps`
  // accepted and waiting for the next update. `send(session, steps, with_weights)` delivers one
  // (with_weights: the worker's weights are older) and returns whether it was queued; only a
  // delivered grant counts as outstanding.
  using GrantSender = std::function<bool(const Session&, int64_t steps, bool with_weights)>;
  void Grant(uint64_t version, int64_t pending_steps, SessionClock::time_point now, const GrantSender& send);

  size_t size() const { return sessions_.size(); }
  bool empty() const { return sessions_.empty(); }
  const std::unordered_map<uint64_t, Session>& sessions() const { return sessions_; }
  const std::deque<Session>& departed() const { return departed_; }

 private:
  RuntimeConfig runtime_;
  int64_t batch_steps_, episode_steps_;
  int default_envs_;
  std::mt19937_64 id_rng_;
  std::unordered_map<uint64_t, Session> sessions_;
  std::unordered_map<std::string, uint64_t> routing_to_session_;
  std::deque<Session> departed_;
};

}  // namespace marla

#endif  // MARLA_LEARNER_SESSION_TABLE_H_
