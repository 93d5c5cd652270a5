// Environment step + classical policy throughput, in agent-steps per second on one core
// (items_per_second). M = 10, K = 2 independent, the paper's default scenario.
#include <benchmark/benchmark.h>

#include <vector>

#include "env/config.h"
#include "env/vec_env.h"
#include "evaluation/policy.h"
#include "policies/classical_policies.h"
#include "policies/observation_model.h"

namespace marla {
namespace {

EnvSpec DefaultSpec(const char* messages) {
  return MakeEnvSpec(
      ParseExperimentConfig(std::string("env { num_processes: 10 peer_evidence: false messages: ") + messages + " }",
                            "bench")
          .env());
}

void RunPolicy(benchmark::State& state, const std::string& policy_name, const char* messages) {
  const EnvSpec spec = DefaultSpec(messages);
  const int envs = static_cast<int>(state.range(0));
  VecEnv env(WithObservationModel(spec), envs, 1);
  auto policy = MakeClassicalPolicy(policy_name, spec, 1);
  std::vector<int32_t> actions(envs * spec.num_agents), decl(envs * spec.num_agents);
  int64_t agent_steps = 0;
  for (auto _ : state) {
    policy->Act(env, actions, decl);
    env.Step(actions, decl);
    agent_steps += static_cast<int64_t>(envs) * spec.num_agents;
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(agent_steps);
}

// Slots restart at once, so every agent slot does one agent-step (a sample or a stop) per Step.
void BM_StepThreshold(benchmark::State& state) { RunPolicy(state, "threshold:0.99", "NONE"); }
void BM_StepThresholdMessages(benchmark::State& state) { RunPolicy(state, "threshold:0.99", "LAST_ACTION"); }
void BM_StepFusion(benchmark::State& state) { RunPolicy(state, "fusion:0.99", "LAST_ACTION"); }
void BM_StepPooled(benchmark::State& state) { RunPolicy(state, "pooled:0.99", "LAST_ACTION"); }

// Observations for a learned actor: posterior + messages as floats, every agent slot.
void BM_WriteObservations(benchmark::State& state) {
  const EnvSpec spec = DefaultSpec("LAST_ACTION");
  const int envs = static_cast<int>(state.range(0));
  VecEnv env(WithObservationModel(spec), envs, 1);
  std::vector<float> obs(static_cast<size_t>(envs) * spec.num_agents * spec.observation_size());
  for (auto _ : state) {
    env.WriteObservations(obs);
    benchmark::DoNotOptimize(obs.data());
  }
  state.SetItemsProcessed(state.iterations() * envs * spec.num_agents);
}

BENCHMARK(BM_StepThreshold)->Arg(1)->Arg(64)->Arg(1024);
BENCHMARK(BM_StepThresholdMessages)->Arg(1024);
BENCHMARK(BM_StepFusion)->Arg(1024);
BENCHMARK(BM_StepPooled)->Arg(1024);
BENCHMARK(BM_WriteObservations)->Arg(1024);

}  // namespace
}  // namespace marla

BENCHMARK_MAIN();
