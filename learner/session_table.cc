#include "learner/session_table.h"

#include <algorithm>

namespace marla {
namespace {

double Millis(SessionClock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); }

}  // namespace

SessionTable::SessionTable(const RuntimeConfig& runtime, int64_t batch_steps, int default_envs, int64_t episode_steps,
                           uint64_t id_seed)
    : runtime_(runtime),
      batch_steps_(batch_steps),
      episode_steps_(episode_steps),
      default_envs_(default_envs),
      id_rng_(id_seed) {}

Session SessionTable::Open(const std::string& routing_id, const std::string& name, const std::string& peer,
                           uint64_t incarnation, int num_envs, uint64_t policy_version, SessionClock::time_point now) {
  if (auto old = routing_to_session_.find(routing_id); old != routing_to_session_.end()) Depart(old->second);
  Session session;
  do {
    session.id = id_rng_();
  } while (session.id == 0 || sessions_.count(session.id));
  session.routing_id = routing_id;
  session.name = name;
  session.peer = peer;
  session.incarnation = incarnation;
  session.num_envs = num_envs > 0 ? num_envs : default_envs_;
  session.joined = session.last_seen = now;
  session.joined_version = policy_version;
  session.weights_version = policy_version;
  return session;
}

void SessionTable::Insert(Session session) {
  routing_to_session_[session.routing_id] = session.id;
  const uint64_t id = session.id;
  sessions_.emplace(id, std::move(session));
}

void SessionTable::Depart(uint64_t id) {
  auto it = sessions_.find(id);
  if (it == sessions_.end()) return;
  departed_.push_back(it->second);
  if (departed_.size() > 256) departed_.pop_front();
  routing_to_session_.erase(it->second.routing_id);
  sessions_.erase(it);
}

Session* SessionTable::Find(uint64_t id) {
  auto it = sessions_.find(id);
  return it == sessions_.end() ? nullptr : &it->second;
}

const Session* SessionTable::FindByRouting(const std::string& routing_id) const {
  auto it = routing_to_session_.find(routing_id);
  if (it == routing_to_session_.end()) return nullptr;
  auto s = sessions_.find(it->second);
  return s == sessions_.end() ? nullptr : &s->second;
}

void SessionTable::Touch(Session& session, const std::string& routing_id, SessionClock::time_point now) {
  if (session.routing_id != routing_id) {
    routing_to_session_.erase(session.routing_id);
    session.routing_id = routing_id;
    routing_to_session_[routing_id] = session.id;
  }
  session.last_seen = now;
}

void SessionTable::Heartbeat(Session& session, uint64_t weights_version, SessionClock::time_point now) {
  session.weights_version = weights_version;
  if (session.granted == 0 || Millis(now - session.grant_time) > 2.0 * runtime_.heartbeat_ms()) EndGrant(session);
}

std::vector<Session> SessionTable::DropSilent(SessionClock::time_point now) {
  std::vector<Session> silent;
  for (const auto& [id, session] : sessions_) {
    if (Millis(now - session.last_seen) > runtime_.worker_timeout_ms()) silent.push_back(session);
  }
  for (const Session& s : silent) Depart(s.id);
  return silent;
}

int64_t SessionTable::MaxSteps(const Session& session) const {
  return session.granted + static_cast<int64_t>(session.num_envs) * episode_steps_;
}

BatchAdmission SessionTable::AdmitBatch(Session& session, uint64_t sequence, int64_t* max_steps) {
  if (sequence <= session.last_sequence) return BatchAdmission::kDuplicate;
  session.last_sequence = sequence;
  if (session.granted == 0) return BatchAdmission::kNoGrant;
  *max_steps = MaxSteps(session);
  EndGrant(session);
  return BatchAdmission::kAccepted;
}

void SessionTable::EndGrant(Session& session) {
  session.granted = 0;
  session.wants_grant = true;
}

bool SessionTable::AwaitsGrant(uint64_t version, SessionClock::time_point batch_complete,
                               SessionClock::time_point now) const {
  if (runtime_.mode() != RuntimeConfig::SYNC || Millis(now - batch_complete) > runtime_.straggler_ms()) return false;
  for (const auto& [id, s] : sessions_) {
    if (s.granted > 0 && s.grant_version == version) return true;
  }
  return false;
}

uint64_t SessionTable::MaxLag() const { return runtime_.mode() == RuntimeConfig::SYNC ? 0 : runtime_.max_policy_lag(); }

void SessionTable::Grant(uint64_t version, int64_t pending_steps, SessionClock::time_point now,
                         const GrantSender& send) {
  const bool sync = runtime_.mode() == RuntimeConfig::SYNC;
  int64_t outstanding = 0;
  double oldest_ms = 0;
  for (const auto& [id, s] : sessions_) {
    if (s.granted > 0 && s.grant_version == version) {
      outstanding += s.granted;
      oldest_ms = std::max(oldest_ms, Millis(now - s.grant_time));
    }
  }
  for (auto& [id, s] : sessions_) {
    if (!s.wants_grant) continue;
    int64_t steps = runtime_.grant_steps() > 0
                        ? runtime_.grant_steps()
                        : std::max<int64_t>(1, (batch_steps_ + sessions_.size() - 1) / sessions_.size());
    if (sync) {
      // A complete batch waits only for the grants still out at its version (AwaitsGrant): a
      // grant made now would hold the update up for nothing.
      if (pending_steps >= batch_steps_) continue;
      const int64_t need = batch_steps_ - pending_steps - outstanding;
      if (need > 0) {
        steps = std::min(steps, need);
      } else if (oldest_ms <= runtime_.straggler_ms()) {
        continue;  // the batch is fully granted: wait for it rather than make stale data
      }
    }
    s.wants_grant = false;  // a heartbeat asks again if this send is lost
    if (!send(s, steps, s.weights_version != version)) continue;
    s.weights_version = version;
    s.granted = steps;
    s.grant_version = version;
    s.grant_time = now;
    outstanding += steps;
  }
}

}  // namespace marla
