#include "learner/warm_start.h"

#include <cmath>
#include <memory>
#include <vector>

#include "env/config.h"
#include "env/rng.h"
#include "evaluation/eval_stats.h"
#include "evaluation/policy.h"
#include "learner/demonstrations.h"
#include "policies/classical_policies.h"

namespace marla {

std::string ResolveWarmStart(const PpoConfig& ppo, const EnvSpec& spec, uint64_t seed) {
  if (ppo.warm_start().empty() || ppo.warm_start() == "none") return "";
  if (ppo.warm_start() != "auto") return ppo.warm_start();
  // The best P of the classical rules that use the same channel, on episodes of their own. Fusion
  // and aif declare the argmax of their fused belief; an actor can copy that only when it names
  // the process itself (LEARNED). Under the other rules an agent declares from its own posterior,
  // and imitating fusion's sampling alone was measured worse than the threshold rule (M = 10).
  // aif is a candidate beside fusion: it reads the peers' sampling too, and a copy of aif is the
  // start that PPO improved on (docs/learning.md, "A longer budget, and a warm start from aif").
  const bool reads_channel = spec.messages != NONE && spec.num_agents > 1 && spec.declaration == LEARNED;
  const std::vector<std::string> kinds =
      reads_channel ? std::vector<std::string>{"fusion", "aif"} : std::vector<std::string>{"threshold"};
  EvalOptions eval;
  eval.episodes = 2000;
  eval.seed = DeriveSeed(seed, 0xA071);
  std::string best;
  double best_risk = INFINITY;
  for (const std::string& kind : kinds) {
    for (const char* p : {"0.7", "0.8", "0.9", "0.95", "0.98", "0.99"}) {
      const std::string name = kind + ":" + p;
      std::unique_ptr<TeamPolicy> policy = MakeClassicalPolicy(name, spec, DeriveSeed(seed, 0xA070));
      const double risk = Evaluate(spec, *policy, eval).bayes_risk.mean;
      if (risk < best_risk) {
        best_risk = risk;
        best = name;
      }
    }
  }
  return best;
}

std::optional<ImitationStats> WarmStart(PpoLearner& learner, const EnvSpec& spec, const PpoConfig& ppo, uint64_t seed) {
  const std::string teacher_name = ResolveWarmStart(ppo, spec, seed);
  if (teacher_name.empty()) return std::nullopt;
  std::unique_ptr<TeamPolicy> teacher;
  try {
    teacher = MakeClassicalPolicy(teacher_name, spec, DeriveSeed(seed, 0xDE30));
  } catch (const PolicySpecError& e) {
    throw ConfigError("config: ppo.warm_start = \"" + ppo.warm_start() + "\": " + e.what());
  }
  if (!teacher) {
    throw ConfigError("config: ppo.warm_start = \"" + ppo.warm_start() +
                      "\": not a classical policy (auto, none, threshold:P, random:P, fusion:P, fusion-code:P, "
                      "fusion-code-compact:P, pooled-code:P or aif:P)");
  }
  if (!teacher->decentralized()) {
    throw ConfigError("config: ppo.warm_start = \"" + ppo.warm_start() +
                      "\": a centralized policy cannot be imitated from each agent's own observations");
  }
  const Demonstrations demo =
      CollectDemonstrations(spec, *teacher, ppo.rollout_envs(), DeriveSeed(seed, 0xDE31), ppo.warm_start_steps());
  // Imitation has its own step size and small minibatches: it is plain supervised learning and
  // should not inherit PPO's (fine-tuning) settings.
  ImitationStats stats = learner.Imitate(demo, ppo.warm_start_epochs(), /*minibatch=*/256, ppo.warm_start_lr());
  stats.teacher = teacher_name;
  return stats;
}

}  // namespace marla
