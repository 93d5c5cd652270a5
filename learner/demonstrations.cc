#include "learner/demonstrations.h"

#include "env/vec_env.h"
#include "policies/observation_model.h"

namespace marla {

Demonstrations CollectDemonstrations(const EnvSpec& spec, TeamPolicy& teacher, int num_envs, uint64_t seed,
                                     int64_t min_rows) {
  VecEnv env(WithObservationModel(spec), num_envs, seed, /*max_episodes=*/-1);
  Demonstrations demo;
  demo.observation_size = spec.observation_size();
  demo.num_actions = spec.num_actions();
  const size_t slots = static_cast<size_t>(num_envs) * spec.num_agents;
  std::vector<int32_t> actions(slots, 0), declarations(slots, kRuleDeclaration);
  std::vector<float> obs(demo.observation_size);
  std::vector<uint8_t> legal(demo.num_actions);
  bool draining = false;
  while (env.any_live()) {
    teacher.Act(env, actions, declarations);
    ForEachActiveSlot(env, [&](int s, int, int) {
      env.WriteObservation(s, obs.data());
      env.WriteLegalActions(s, legal.data());
      demo.observation.insert(demo.observation.end(), obs.begin(), obs.end());
      demo.legal.insert(demo.legal.end(), legal.begin(), legal.end());
      demo.action.push_back(actions[s]);
    });
    env.Step(actions, declarations);
    if (!draining && demo.rows() >= min_rows) {
      draining = true;
      env.set_max_episodes(env.next_episode());
    }
  }
  return demo;
}

}  // namespace marla
