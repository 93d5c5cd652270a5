// RunLearner: the learner process of the distributed runtime (marla-learner). It binds one
// ROUTER socket; any number of workers (DEALER) join with Hello, receive the experiment config,
// a fresh episode stream and the current weights (Assignment), and then collect episodes when
// granted (Grant) and send them back (TrajectoryData). The learner trains with PPO whenever a
// batch is full and sends the new weights with the next grants. See ARCHITECTURE.md.
//
// Guarantees:
//  - the learner never blocks on a worker: sends are non-blocking, a worker silent for
//    runtime.worker_timeout_ms is dropped and its grant goes to others;
//  - memory is bounded: at most one grant per worker is outstanding, socket queues have
//    high-water marks, frames above kMaxFrameBytes are refused by ZeroMQ;
//  - every received message is checked (batch_check/); bad ones are counted by reason, warned
//    about at most every few seconds per sender, and never reach training;
//  - each batch is accepted at most once: (session, sequence) must increase, sessions are
//    learner-issued and die with the learner process, so pre-crash data is refused after a
//    restart.
// Counters and per-session figures are written to <run_dir>/ingest.json after every update.
//
// The parts: learner/learner_socket.h (the ROUTER socket), learner/session_table.h (sessions and
// the grant policy), learner/training_driver.h (the updates, metrics and checkpoints, shared with
// the in-process trainer), learner/ingest_report.h (ingest.json); learner_server.cc is the loop
// that checks each message and wires them together.
#ifndef MARLA_LEARNER_LEARNER_SERVER_H_
#define MARLA_LEARNER_LEARNER_SERVER_H_

#include <atomic>
#include <cstdint>
#include <functional>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>

#include "learner/ingest_report.h"
#include "marla/config.pb.h"
#include "process/progress.h"

namespace marla {

class DataParallelGroup;

struct LearnerOptions {
  std::string bind = "tcp://127.0.0.1:5555";
  std::string run_dir;
  bool resume = false;                  // continue from run_dir's latest checkpoint
  std::optional<uint64_t> total_steps;  // overrides ppo.total_agent_steps
  const std::atomic<bool>* stop = nullptr;
  // Called once the socket is bound, with the resolved endpoint (port 0 → the real port).
  std::function<void(const std::string& endpoint)> on_bound;
  std::function<void(const TrainProgress&)> on_update;
  // Capacity measurement: accept, check and decode batches as usual, then drop them; never
  // train. (marla-learner --ingest-only; bench/ingest_bench.)
  bool ingest_only = false;
  // Recompute every batch's behaviour log-probabilities with the granted actor (batch_check/).
  // Off only to measure what the check costs (bench/ingest_bench).
  bool verify_behaviour = true;
  // CURVE (wire/curve.h): the learner's secret key (Z85) and the workers' public keys it
  // admits. Empty: plaintext, and then only a loopback endpoint is accepted unless
  // insecure_bind_all is set.
  std::string curve_secret;
  std::set<std::string> allowed_keys;
  bool insecure_bind_all = false;
  // Data-parallel learner ranks (learner/learner_rank.h): this process is rank 0. Not owned.
  DataParallelGroup* ranks = nullptr;
};

struct LearnerReport {
  uint64_t agent_steps = 0, episodes = 0, updates = 0;
  double wall_seconds = 0;
  std::string final_checkpoint;
  bool stopped_early = false;
  IngestCounters ingest;
};

// The endpoint could not be bound (in use, bad address): nothing was trained.
class ListenError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Throws ConfigError / CheckpointError for a bad config or run directory (ConfigError also for
// a non-loopback endpoint without CURVE), ListenError when the endpoint cannot be bound, and
// zmq::error_t only for a ZeroMQ failure after that (never because of what a worker sent).
// Returns when the step budget is reached or *stop is set, after a final checkpoint and a
// Shutdown to every worker.
LearnerReport RunLearner(const ExperimentConfig& config, const LearnerOptions& options);

}  // namespace marla

#endif  // MARLA_LEARNER_LEARNER_SERVER_H_
