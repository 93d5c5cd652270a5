// RolloutCollector: runs the actor on a VecEnv and returns complete episodes as a
// TrajectoryBatch. Collection stops starting episodes once `min_steps` agent-steps are done and
// finishes the ones in flight, so every episode in a batch was played by one policy version
// from start to end (as RLlib's complete-episode batches).
#ifndef MARLA_ROLLOUT_WORKER_COLLECTOR_H_
#define MARLA_ROLLOUT_WORKER_COLLECTOR_H_

#include <memory>
#include <vector>

#include "env/vec_env.h"
#include "policies/actor_policy.h"
#include "wire/trajectory.h"

namespace marla {

class RolloutCollector {
 public:
  // Episodes are numbered from `first_episode` on; streams derive from `seed`.
  // `reward_shaping`: ppo.reward_shaping (see config.proto); 0 leaves the team rewards as they
  // are, so an agent's rewards sum to minus its episode's Bayes risk.
  RolloutCollector(const EnvSpec& spec, int num_envs, uint64_t seed, int64_t first_episode = 0,
                   double reward_shaping = 0.0);

  TrajectoryBatch Collect(const std::shared_ptr<const ActorNetwork>& actor, int64_t min_steps);
  int64_t next_episode() const { return env_.next_episode(); }

 private:
  struct Step {
    int32_t action;
    float log_prob;
    float reward;
    int32_t anomaly;
  };
  void Shape(int slot);  // adds the shaping terms to one finished agent trajectory

  EnvSpec spec_;
  VecEnv env_;
  std::unique_ptr<ActorPolicy> policy_;
  uint64_t seed_;
  double reward_shaping_;
  // Per agent slot: the current episode's steps and their observation / state / legal rows.
  std::vector<std::vector<Step>> steps_;
  std::vector<std::vector<float>> obs_, state_;
  std::vector<std::vector<uint8_t>> legal_;
};

}  // namespace marla

#endif  // MARLA_ROLLOUT_WORKER_COLLECTOR_H_
