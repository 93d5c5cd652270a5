// PpoLearner: the MARLA learner. One actor shared by all agents (input: the agent's own
// observation; output: logits over its actions, illegal ones masked) and a separate centralized
// critic (input: the global state plus the agent's one-hot index), trained with PPO (clipped
// surrogate + adaptive KL penalty) on GAE advantages. Values are computed here at update time;
// rollouts carry only behaviour log-probabilities and the policy version.
//
// LibTorch stays behind this header (pimpl): including it costs nothing.
// Not thread-safe. torch::set_num_threads(ppo.num_threads) is called at construction.
#ifndef MARLA_LEARNER_PPO_LEARNER_H_
#define MARLA_LEARNER_PPO_LEARNER_H_

#include <memory>
#include <optional>
#include <stdexcept>
#include <string>

#include "env/env_spec.h"
#include "learner/demonstrations.h"
#include "marla/config.pb.h"
#include "marla/policy.pb.h"
#include "wire/trajectory.h"

namespace marla {

struct UpdateStats {
  double policy_loss = 0, value_loss = 0, kl = 0, entropy = 0, kl_coeff = 0, lr = 0;
  double explained_variance = 0, clip_fraction = 0;
  int64_t samples = 0;
  int skipped_minibatches = 0;  // non-finite loss or gradient: no optimizer step taken
};

// An update that could not be made (every minibatch non-finite, or the result non-finite). The
// learner is left exactly as before the update: parameters, Adam state, KL coefficient, version.
class UpdateError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct ImitationStats {
  double first_epoch_loss = 0, last_epoch_loss = 0;  // mean cross-entropy (nats)
  double accuracy = 0;                               // greedy actor == teacher, after training
  std::string teacher;                               // the classical policy imitated
};

class DataParallelGroup;

class PpoLearner {
 public:
  // `ppo` must come from ValidatedPpoConfig. Weights are initialised from `seed`. It calls
  // KeepLargeBuffersOnTheHeap (process/heap.h), so that an update's tensors stay on the heap
  // instead of being mapped and faulted in each time.
  PpoLearner(const EnvSpec& spec, const PpoConfig& ppo, uint64_t seed);
  ~PpoLearner();
  PpoLearner(const PpoLearner&) = delete;
  PpoLearner& operator=(const PpoLearner&) = delete;

  // One PPO update on a batch of complete trajectories; advances the policy version.
  // `agent_steps` (the run's counter) selects the learning rate of the schedule.
  // Throws std::invalid_argument if the batch does not fit the spec. A minibatch whose loss or
  // gradient is not finite is skipped before the optimizer steps; if no minibatch was usable or
  // the result is not finite, everything is restored and UpdateError is thrown.
  UpdateStats Update(const TrajectoryBatch& batch, uint64_t agent_steps);

  // Behaviour cloning: trains the actor to take the demonstrated actions (cross-entropy over
  // the legal ones; under LEARNED_SYMBOLS over the base actions, marginal over the symbols, unless
  // some demonstrated action carries a symbol other than 0: then over the whole action) for
  // `epochs` passes, with an Adam of its own; the critic and the PPO
  // optimizer are untouched. Advances the policy version. Throws std::invalid_argument if the
  // demonstrations do not fit the spec.
  ImitationStats Imitate(const Demonstrations& demo, int epochs, int minibatch, double lr);

  ActorWeights ExportActor() const;
  uint64_t policy_version() const;
  double kl_coeff() const;
  // ppo.lr_drop_fraction: the policy version whose update first ran at the lowered rate.
  std::optional<uint64_t> lr_dropped_at_version() const;

  // Data-parallel updates with the other ranks of `group` (learner/data_parallel.h; not owned,
  // nullptr: this rank alone). Every rank calls it (a collective): the others take rank 0's
  // parameters, optimiser state, KL coefficient, version and seed, whatever they held (a fresh
  // learner, a resumed one, a warm start). Then every rank must call Update with the same
  // batches and agent_steps; each takes the gradient of its shard of each minibatch, and the
  // gradients and loss terms are summed over the ranks before each optimiser step, so the ranks
  // stay equal. A minibatch must have at least one row per rank. A rank that has gone makes
  // Update throw DataParallelError, with this learner left as before the update.
  void SetDataParallel(DataParallelGroup* group);
  // A hash of every parameter's bytes: equal on every rank of a data-parallel run.
  uint64_t ParameterHash() const;

  // Checkpoint state: modules, optimizer, KL coefficient and policy version.
  void SaveState(Checkpoint& checkpoint) const;
  void LoadState(const Checkpoint& checkpoint);

  // For tests: the actor's logits (unmasked), computed by LibTorch. A recurrent actor reads the
  // rows as agent trajectories ending where `last` is 1 (empty: each row an episode's first step).
  std::vector<float> ActorLogits(const std::vector<float>& observations, int batch,
                                 const std::vector<uint8_t>& last = {}) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace marla

#endif  // MARLA_LEARNER_PPO_LEARNER_H_
