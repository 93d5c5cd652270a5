// The parts of a PPO update that read the batch but need no tensors: the check that a batch fits
// the scenario, the critic's input rows, and the minibatches of an epoch.
#ifndef MARLA_LEARNER_PPO_BATCH_H_
#define MARLA_LEARNER_PPO_BATCH_H_

#include <cstdint>
#include <random>
#include <vector>

#include "env/env_spec.h"
#include "marla/config.pb.h"
#include "wire/trajectory.h"

namespace marla {

// What PpoLearner::Update trains on must be what a VecEnv of `spec` writes: shapes, legal
// actions (under LEARNED_SYMBOLS the same base actions with every symbol), agents and (when the
// critic sees it) the anomaly. Throws std::invalid_argument.
void CheckBatchFitsScenario(const EnvSpec& spec, bool sees_anomaly, const TrajectoryBatch& batch);

// The critic's input, one row per step: the global state followed by the agent's one-hot
// index (and, as `ppo` asks, the anomaly's one-hot and every agent's posterior as log-odds).
struct CriticInput {
  std::vector<float> rows;  // steps x width
  int width = 0;
};
CriticInput MakeCriticInput(const EnvSpec& spec, const PpoConfig& ppo, const TrajectoryBatch& batch);

// One minibatch's rows; for a recurrent actor also its whole chunks, in the order of `chunks`.
struct Minibatch {
  std::vector<int64_t> rows, chunks;
};

// The minibatches of one epoch over `n` rows. Rows (when `chunk_start` is not empty: the chunks
// starting there, `chunk_length` rows each) in a fresh random order, cut into minibatches of
// `mb` rows (chunks until at least `mb` rows); a short last one is dropped unless it is the only
// one. `order` holds the rows' or chunks' indices and is shuffled in place by `rng`, so
// successive epochs continue one random stream.
std::vector<Minibatch> EpochMinibatches(int64_t n, int64_t mb, const std::vector<int64_t>& chunk_start,
                                        const std::vector<int64_t>& chunk_length, std::vector<int64_t>& order,
                                        std::mt19937_64& rng);

}  // namespace marla

#endif  // MARLA_LEARNER_PPO_BATCH_H_
