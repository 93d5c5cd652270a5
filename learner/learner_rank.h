// The protocol between learner rank 0 (marla-learner with workers, run directory, checkpoints)
// and the other ranks of a data-parallel run (marla-learner --rank R, no workers, no files),
// as collectives of a DataParallelGroup (learner/data_parallel.h), in this order:
//   1. rank 0's effective config (ShareConfig / ReceiveConfig);
//   2. its learner state (PpoLearner::SetDataParallel);
//   3. per update: the batch and the run's agent-steps (ShareBatch), then the update's
//      all-reduces; after every kParameterCheckEvery-th update the ranks' parameter hashes
//      (CheckRanksAgree); an empty message ends the run (ShareStop).
// Every rank runs the same updates on the same data from the same state, so the parameters stay
// equal; a mismatch is an error that names the update.
#ifndef MARLA_LEARNER_LEARNER_RANK_H_
#define MARLA_LEARNER_LEARNER_RANK_H_

#include <cstdint>

#include "learner/data_parallel.h"
#include "marla/config.pb.h"
#include "wire/trajectory.h"

namespace marla {

class PpoLearner;

inline constexpr uint64_t kParameterCheckEvery = 10;

void ShareConfig(DataParallelGroup& group, const ExperimentConfig& config);
ExperimentConfig ReceiveConfig(DataParallelGroup& group);
void ShareBatch(DataParallelGroup& group, const TrajectoryBatch& batch, uint64_t agent_steps);
void ShareStop(DataParallelGroup& group);
// After update `update` (1-based): every kParameterCheckEvery updates, throws
// DataParallelError when a rank's parameters differ from rank 0's.
void CheckRanksAgree(DataParallelGroup& group, const PpoLearner& learner, uint64_t update);

// A rank other than 0: receives the config and rank 0's state, then trains on every batch rank
// 0 shares until it says stop (returns the updates made). Throws DataParallelError when rank 0
// is gone.
uint64_t ServeAsLearnerRank(DataParallelGroup& group);

}  // namespace marla

#endif  // MARLA_LEARNER_LEARNER_RANK_H_
