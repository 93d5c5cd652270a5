#include "rollout_worker/evaluate.h"

#include <algorithm>
#include <vector>

#include "common/actor_policy.h"
#include "common/checkpoint_file.h"

namespace marla {

EvalSummary Evaluate(const EnvSpec& spec, TeamPolicy& policy, const EvalOptions& options) {
  if (options.episodes < 1) throw std::invalid_argument("Evaluate: episodes must be >= 1");
  const int envs = static_cast<int>(std::min<int64_t>(std::max(1, options.num_envs), options.episodes));
  VecEnv env(spec, envs, options.seed, options.episodes);
  EvalStats stats(spec, options.episodes);
  const size_t slots = static_cast<size_t>(envs) * spec.num_agents;
  std::vector<int32_t> actions(slots, 0), declarations(slots, kRuleDeclaration);
  int64_t last_report = 0;
  while (env.any_live()) {
    policy.Act(env, actions, declarations);
    env.Step(actions, declarations);
    stats.AddFinished(env);
    if (options.on_progress && stats.recorded() - last_report >= 10000) {
      last_report = stats.recorded();
      options.on_progress(last_report);
    }
  }
  if (options.on_progress) options.on_progress(stats.recorded());
  EvalSummary summary = stats.Summarize(policy.name());
  summary.centralized = !policy.decentralized();
  return summary;
}

std::unique_ptr<TeamPolicy> MakePolicy(const std::string& text, const EnvSpec& spec, uint64_t seed, bool greedy) {
  const std::string prefix = "checkpoint:";
  if (text.rfind(prefix, 0) == 0) {
    const std::string path = text.substr(prefix.size());
    try {
      const std::string file = ResolveCheckpointPath(path);
      const Checkpoint checkpoint = ReadCheckpoint(file);
      auto network = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(checkpoint.actor()));
      return std::make_unique<ActorPolicy>(network, spec, greedy, DeriveSeed(seed, 0xE7A1),
                                           text + (greedy ? " (greedy)" : ""));
    } catch (const CheckpointError& e) {
      throw PolicySpecError("policy '" + text + "': " + e.what());
    } catch (const WeightsError& e) {
      throw PolicySpecError("policy '" + text + "': " + e.what());
    }
  }
  if (auto policy = MakeClassicalPolicy(text, spec, seed)) return policy;
  throw PolicySpecError("unknown policy '" + text +
                        "': expected threshold:P, random:P, fusion:P or pooled:P with P in (0, 1), or checkpoint:PATH");
}

}  // namespace marla
