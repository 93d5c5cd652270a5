#include "learner/learner_rank.h"

#include <spdlog/spdlog.h>

#include <cstring>
#include <string>

#include "env/config.h"
#include "learner/ppo_learner.h"
#include "wire/wire.h"

namespace marla {

void ShareConfig(DataParallelGroup& group, const ExperimentConfig& config) {
  std::string bytes = config.SerializeAsString();
  group.Broadcast(bytes, "the config");
}

ExperimentConfig ReceiveConfig(DataParallelGroup& group) {
  std::string bytes;
  group.Broadcast(bytes, "the config");
  ExperimentConfig config;
  if (!config.ParseFromString(bytes)) throw DataParallelError("learner ranks: rank 0's config does not parse");
  return config;
}

void ShareBatch(DataParallelGroup& group, const TrajectoryBatch& batch, uint64_t agent_steps) {
  std::string bytes(sizeof agent_steps, '\0');
  std::memcpy(bytes.data(), &agent_steps, sizeof agent_steps);
  bytes += ToWire(batch, 0).SerializeAsString();
  group.Broadcast(bytes, "a batch");
}

void ShareStop(DataParallelGroup& group) {
  std::string empty;
  group.Broadcast(empty, "the end of the run");
}

void CheckRanksAgree(DataParallelGroup& group, const PpoLearner& learner, uint64_t update) {
  if (update % kParameterCheckEvery != 0) return;
  const auto hashes = group.AllGather(learner.ParameterHash(), "the parameter hashes");
  for (size_t r = 1; r < hashes.size(); ++r) {
    if (hashes[r] != hashes[0]) {
      throw DataParallelError("learner ranks: after update " + std::to_string(update) + " rank " + std::to_string(r) +
                              "'s parameters differ from rank 0's");
    }
  }
}

uint64_t ServeAsLearnerRank(DataParallelGroup& group) {
  const ExperimentConfig config = ReceiveConfig(group);
  PpoLearner learner(MakeEnvSpec(config.env()), ValidatedPpoConfig(config.ppo()), config.seed());
  learner.SetDataParallel(&group);
  spdlog::info("learner rank {} of {}: joined at policy v{}", group.rank(), group.ranks(), learner.policy_version());
  uint64_t updates = 0;
  for (;;) {
    std::string bytes;
    group.Broadcast(bytes, "a batch");
    if (bytes.empty()) break;
    uint64_t agent_steps = 0;
    TrajectoryData data;
    if (bytes.size() < sizeof agent_steps ||
        !data.ParseFromArray(bytes.data() + sizeof agent_steps, static_cast<int>(bytes.size() - sizeof agent_steps))) {
      throw DataParallelError("learner ranks: a batch from rank 0 does not parse");
    }
    std::memcpy(&agent_steps, bytes.data(), sizeof agent_steps);
    try {
      learner.Update(FromWire(data), agent_steps);
    } catch (const UpdateError&) {  // rank 0 drops the same batch: it computes the same
      continue;
    }
    ++updates;
    CheckRanksAgree(group, learner, learner.policy_version());
  }
  return updates;
}

}  // namespace marla
