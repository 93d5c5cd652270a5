// DataParallelGroup: the learner ranks of one run, joined over torch.distributed's c10d with
// ProcessGroupGloo (part of Debian's LibTorch), for data-parallel PPO: every rank holds the same
// batch and the same parameters, computes the gradient of its shard of each minibatch, and the
// shards' gradients are summed (all-reduce) before every optimiser step, so every rank takes
// the same step (PpoLearner::SetDataParallel).
//
// Rendezvous: "file:PATH" (a c10d FileStore: ranks on one host or a shared filesystem; the
// file must not exist before the run and is left behind) or "tcp:HOST:PORT" (a c10d TCPStore
// served by rank 0, e.g. under srun). Collectives that wait longer than `timeout` (a rank died
// or hangs) throw DataParallelError, which names the operation, so the run can stop cleanly.
#ifndef MARLA_LEARNER_DATA_PARALLEL_H_
#define MARLA_LEARNER_DATA_PARALLEL_H_

#include <chrono>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace marla {

class DataParallelError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class DataParallelGroup {
 public:
  // Blocks until all `ranks` ranks have joined (or `timeout` passes: DataParallelError).
  // Throws std::invalid_argument for a rank outside [0, ranks) or a malformed rendezvous.
  // `interface` is the network interface (e.g. "eth1") this rank's gradients travel on; empty:
  // ProcessGroupGloo's default device (the address this host's name resolves to), which a
  // multi-homed host may resolve to another network than the one the ranks share. An interface
  // that does not exist here is a DataParallelError that names it, before the rendezvous.
  static std::unique_ptr<DataParallelGroup> Join(const std::string& rendezvous, int rank, int ranks,
                                                 std::chrono::milliseconds timeout, const std::string& interface = "");
  ~DataParallelGroup();

  int rank() const { return rank_; }
  int ranks() const { return ranks_; }

  // Sums values[0 .. count) over the ranks, in place. `what` names them in an error.
  void AllReduceSum(float* values, int64_t count, const char* what);
  // Rank 0's `bytes` replace every other rank's.
  void Broadcast(std::string& bytes, const char* what);
  // Every rank's value, by rank.
  std::vector<uint64_t> AllGather(uint64_t value, const char* what);

 private:
  struct Impl;
  DataParallelGroup(std::unique_ptr<Impl> impl, int rank, int ranks);
  std::unique_ptr<Impl> impl_;
  int rank_, ranks_;
};

// The rows [begin, end) of a minibatch of `rows` that `rank` of `ranks` takes: contiguous
// shards, the first rows % ranks one row longer.
struct Shard {
  int64_t begin, end;
};
Shard ShardOf(int64_t rows, int rank, int ranks);

}  // namespace marla

#endif  // MARLA_LEARNER_DATA_PARALLEL_H_
