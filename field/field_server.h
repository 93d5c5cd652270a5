// RunField: the environment's side of a deployed team (marla-field). It serves the samples of
// the M processes to agent processes that ask for them, from the simulator's episode streams
// (env/episode_draws.h: episode n of seed S is the episode `marla eval --seed S` plays), and
// scores every episode (samples, declarations, Bayes risk) into a results file.
//
// With a replay file (FieldOptions::replay) it serves recorded observations instead.
//
// It paces the rounds (ARCHITECTURE.md, "The deployed team"): round r of episode n begins with
// a FieldRound to every agent still in the episode; each active agent answers with one AgentAct
// (a sample, answered at once with its value, or a stop with its declaration) before
// `act_deadline`. An agent that misses it, or breaks the protocol, is out of the episode: its
// peers are told it is no longer alive (they stop waiting for it and see it as silent), it is
// scored with the samples it took and the declaration it made (none: wrong), and it is sent
// FieldDropped so it can join again. A new AgentHello for a seat (a restarted process) takes
// the seat from the next episode on. Nothing an agent sends can crash the field or stall it
// past the deadlines: bad frames are refused and counted.
#ifndef MARLA_FIELD_FIELD_SERVER_H_
#define MARLA_FIELD_FIELD_SERVER_H_

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <set>
#include <string>
#include <vector>

#include "env/env_spec.h"
#include "env/episode_draws.h"
#include "evaluation/eval_stats.h"

namespace marla {

struct FieldEpisode;
class ReplaySource;

struct FieldOptions {
  EnvSpec spec;
  uint64_t seed = 1;
  int64_t episodes = 1000;
  std::string bind = "tcp://127.0.0.1:*";
  // CSV, one row per episode, flushed as each ends ("": none). An existing file is resumed, not
  // overwritten: its episodes are not played again (field/results_file.h).
  std::string results_path;
  // Prometheus text file of the field's counters (field/field_metrics.h), "": none.
  std::string metrics_path;
  std::chrono::milliseconds act_deadline{2000};
  // Before the first episode: how long to wait for all K agents. After a seat empties (its
  // agent died or was dropped), how long the next episode waits for it before playing without
  // it; later episodes do not wait, and the agent joins at the episode after its AgentHello.
  std::chrono::milliseconds join_timeout{60000};
  std::chrono::milliseconds rejoin_wait{2000};
  // Recorded observations instead of the simulator's (field/replay.h): the field plays the
  // file's episodes in ascending order, at most `episodes` of them.
  const ReplaySource* replay = nullptr;
  // CURVE (wire/curve.h): with a secret key the field is a CURVE server that admits only the
  // agents' public keys in `allowed`; empty: plaintext. With `agent_public` (agent k's public
  // key at index k) a hello for seat k is taken only from the process holding k's key, so one
  // team member cannot take another's seat.
  std::string curve_secret;
  std::set<std::string> allowed;
  std::vector<std::string> agent_public;
  // The token every peer frame of this team carries; 0: drawn at random (a test fixes it to
  // play the part of an attacker who knows it).
  uint32_t team_token = 0;
  const std::atomic<bool>* stop = nullptr;
  std::function<void(const std::string&)> on_bound;                          // the endpoint bound (port resolved)
  std::function<void(int agent, const std::string& peer_endpoint)> on_join;  // an AgentHello accepted
  std::function<void(const FieldEpisode&)> on_episode;                       // an episode scored
};

// One scored episode.
struct FieldEpisode {
  int64_t episode = 0;
  int anomaly = 0;
  int rounds = 0;
  std::vector<int> samples;           // per agent
  std::vector<int32_t> declarations;  // per agent; kNoDeclaration if it never stopped
  std::vector<uint8_t> out;           // per agent: left the episode before it ended
  EpisodeScore score;
};

struct FieldReport {
  int exit_code = 0;
  std::string reason;
  int64_t episodes = 0;  // scored: this run's and those a resumed results file already held
  int64_t resumed = 0;   // of which the results file held at the start
  MeanCi bayes_risk;     // over those `episodes`
  int64_t rounds = 0;
  int64_t agent_timeouts = 0;  // agents put out of an episode for missing a deadline
  int64_t refused = 0;         // frames refused (unparsable, unknown sender, protocol breach)
  int64_t refused_hellos = 0;  // of which hellos (bad seat, scenario, endpoint or key)
  int64_t stale = 0;           // well-formed acts for another round (late), ignored
  int64_t joins = 0;           // AgentHello accepted
  int64_t replay_missing = 0;  // samples asked for that the replay file does not have
  double seconds = 0.0;
  std::vector<FieldEpisode> records;  // every episode this run played, in order
};

// Plays options.episodes episodes; returns when they are scored, on *stop, or when the team
// cannot be formed (exit_code 2, reason says which agents are missing).
FieldReport RunField(const FieldOptions& options);

}  // namespace marla

#endif  // MARLA_FIELD_FIELD_SERVER_H_
