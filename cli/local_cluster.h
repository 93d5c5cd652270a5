// RunLocalCluster: `marla train --workers N`. Starts marla-learner and N marla-worker processes
// (found next to the running `marla` binary), waits for the learner to finish and stops the
// workers. A worker that dies is reported with its exit status and restarted; a stop request
// (Ctrl-C / SIGTERM) is passed to the learner, which writes its final checkpoint and tells the
// workers to stop. Worker logs go to <run_dir>/logs/worker-<i>.log; the learner's progress and
// log stay on this terminal and are copied to nothing else.
#ifndef MARLA_CLI_LOCAL_CLUSTER_H_
#define MARLA_CLI_LOCAL_CLUSTER_H_

#include <atomic>
#include <cstdint>
#include <optional>
#include <string>

namespace marla {

struct ClusterOptions {
  int workers = 2;
  std::string config_path;  // a new run ...
  std::string run_dir;
  bool resume = false;  // ... or continue run_dir
  std::optional<uint64_t> steps;
  int envs_per_worker = 0;  // 0: the config's ppo.rollout_envs
  // Data-parallel learner processes: marla-learner --ranks R, rank 0 the learner the workers
  // talk to, ranks 1 .. R-1 beside it, meeting at <run_dir>/ranks.store.
  int learner_ranks = 1;
  const std::atomic<bool>* stop = nullptr;
  std::string learner_output;  // a file for the learner's stdout/stderr; empty: this terminal
};

struct ClusterReport {
  int exit_code = 0;  // 0 when the learner finished or stopped cleanly
  bool stopped_early = false;
  int worker_restarts = 0;
  std::string message;  // what went wrong, if anything
};

ClusterReport RunLocalCluster(const ClusterOptions& options);

// The directory holding the running executable (for finding marla-learner / marla-worker).
std::string ExecutableDirectory();

}  // namespace marla

#endif  // MARLA_CLI_LOCAL_CLUSTER_H_
