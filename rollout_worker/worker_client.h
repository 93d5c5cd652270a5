// RunWorker: the rollout-worker process of the distributed runtime (marla-worker). It needs only
// the learner's endpoint: it joins (Hello), receives the config, its episode stream and the
// current weights (Assignment), then for every Grant collects complete episodes with the Eigen
// actor and sends them as one TrajectoryData message.
//
// It never gives up on the learner: a learner that restarted answers the old session with a
// Refusal asking to rejoin; one that is silent for `learner_timeout_ms` gets a fresh socket (a
// learner busy validating sends KeepAlive, so only a lost or stuck one is silent).
// Every wait is a poll with a timeout and retries back off exponentially, so a worker without
// a learner sleeps instead of spinning. Everything received is checked; a bad message is
// counted and ignored, never a crash.
#ifndef MARLA_ROLLOUT_WORKER_WORKER_CLIENT_H_
#define MARLA_ROLLOUT_WORKER_WORKER_CLIENT_H_

#include <atomic>
#include <cstdint>
#include <string>

namespace marla {

struct WorkerOptions {
  std::string learner;  // e.g. tcp://127.0.0.1:5555
  int num_envs = 0;     // environments stepped together; 0: the config's ppo.rollout_envs
  std::string name;     // shown in the learner's logs
  const std::atomic<bool>* stop = nullptr;
  int join_retry_ms = 500;  // first Hello retry; doubles up to max_backoff_ms
  int max_backoff_ms = 5000;
  int learner_timeout_ms = 10000;  // silence after which the socket is rebuilt
  // CURVE (wire/curve.h): this worker's secret key and the learner's public key, both Z85.
  // Empty: plaintext.
  std::string curve_secret, server_public;
};

struct WorkerReport {
  int exit_code = 0;  // 0: shut down by the learner or a signal; 2: refused for good
  std::string reason;
  uint64_t batches_sent = 0, steps_sent = 0, send_failures = 0, joins = 0, bad_messages = 0;
};

WorkerReport RunWorker(const WorkerOptions& options);

}  // namespace marla

#endif  // MARLA_ROLLOUT_WORKER_WORKER_CLIENT_H_
