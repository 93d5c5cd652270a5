// RunAgent: one agent of a deployed team (marla-agent), a process of its own. It holds its own
// posterior (a VecEnv in deployed-agent mode, env/vec_env.h), built only from the samples
// the field returns to it and the messages its peers send it, and acts with any decentralized
// TeamPolicy (a checkpoint's Eigen actor or a classical rule), exactly as that policy acts in
// the simulator.
//
// Each round (ARCHITECTURE.md, "The deployed team"): on the field's FieldRound it reads its
// alive peers' messages of the previous round, waiting for each at most `peer_deadline` (one
// that has not arrived by then counts as lost for the round: the agent acts as if nothing came,
// as on a lossy channel), chooses its action, sends it to its peers as a PeerFrame
// (field/peer_frame.h) and to the field, and plays the sample the field returns. A stopped agent
// resends its declaration every round until the episode ends. Frames that are not its team's
// are refused and counted by reason ("size", "version", "team", "sender", "symbol", "round",
// "window": outside the rounds a peer can be in, "duplicate", "forged_sender": under CURVE, a
// sender byte not its key's); none can crash it, and none is dropped uncounted.
#ifndef MARLA_FIELD_AGENT_H_
#define MARLA_FIELD_AGENT_H_

#include <atomic>
#include <chrono>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "env/env_spec.h"
#include "evaluation/policy.h"

namespace marla {

struct AgentOptions {
  EnvSpec spec;
  int agent = 0;
  uint64_t seed = 1;                       // the policy's random streams (as `marla eval --seed`)
  std::string field;                       // the field's endpoint, e.g. tcp://HOST:5560
  std::string bind = "tcp://127.0.0.1:*";  // where peers send this agent their messages
  std::string advertise;                   // the endpoint peers are told ("" = the bound one)
  std::chrono::milliseconds peer_deadline{200};
  // Drop injection for measuring loss: each peer frame that arrives is discarded with this
  // probability (seeded by seed and agent), as if the channel had lost it.
  double drop_incoming = 0.0;
  // No word from the field for this long: say AgentHello again (the field may have restarted).
  std::chrono::milliseconds field_silence{30000};
  const std::atomic<bool>* stop = nullptr;
  // CURVE (wire/curve.h), all or nothing: this agent's secret key, the field's public key,
  // and every agent's public key (index k; this agent's own entry unused). The agent's inbox
  // is a CURVE server admitting only its peers' keys; it reaches the field and each peer as a
  // CURVE client. Empty curve_secret: plaintext.
  std::string curve_secret, field_public;
  std::vector<std::string> agent_public;
};

struct AgentReport {
  int exit_code = 0;
  std::string reason;
  int64_t episodes = 0;           // episodes this agent played to their end
  int64_t rounds = 0;             // rounds it acted or resent in
  int64_t messages_sent = 0;      // peer frames sent
  int64_t bytes_sent = 0;         // their payload bytes
  int64_t messages_received = 0;  // peer frames accepted
  int64_t lost = 0;               // peer messages that missed the round's deadline
  int64_t dropped_injected = 0;   // discarded by drop_incoming
  int64_t late = 0;               // frames for a round already read or an episode over
  // Held frames pushed out of a full buffer, counted: before the first round (the oldest of at
  // most 64 not yet checkable against the token go), and per peer for later episodes (the
  // farthest of at most 4 go).
  int64_t evicted_unverified = 0;
  int64_t evicted_future = 0;
  std::map<std::string, int64_t> refused;  // refused frames by reason
  int64_t joins = 0;
  double decision_seconds = 0.0;  // total time from the peers' messages read to the action sent
  int64_t decisions = 0;
};

AgentReport RunAgent(const AgentOptions& options, TeamPolicy& policy);

}  // namespace marla

#endif  // MARLA_FIELD_AGENT_H_
