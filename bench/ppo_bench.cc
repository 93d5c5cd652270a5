// One PPO update (default 64-64 tanh networks, M = 10, K = 2, LAST_ACTION) on a 4096-step batch
// from real rollouts: items_per_second = samples x epochs per second. Arguments: minibatch size,
// torch threads, actor kind (0 MLP, 1 PERMUTATION_EQUIVARIANT), actor width (both layers).
#include <benchmark/benchmark.h>

#include <memory>

#include "common/actor.h"
#include "common/config.h"
#include "learner/ppo_learner.h"
#include "rollout_worker/collector.h"

namespace marla {
namespace {

void BM_PpoUpdate(benchmark::State& state) {
  const EnvSpec spec = MakeEnvSpec(ParseExperimentConfig("env { num_processes: 10 }", "bench").env());
  PpoConfig ppo;
  ppo.set_minibatch(static_cast<int>(state.range(0)));
  ppo.set_num_threads(static_cast<int>(state.range(1)));
  ppo.set_actor(state.range(2) ? PERMUTATION_EQUIVARIANT : MLP);
  for (int l = 0; l < 2; ++l) ppo.add_actor_hidden(static_cast<int>(state.range(3)));
  ppo.set_epochs(4);
  ppo = ValidatedPpoConfig(ppo);
  PpoLearner learner(spec, ppo, 1);
  RolloutCollector collector(spec, 64, 1);
  auto actor = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(learner.ExportActor()));
  const TrajectoryBatch batch = collector.Collect(actor, 4096);
  for (auto _ : state) learner.Update(batch, 0);
  state.SetItemsProcessed(state.iterations() * batch.steps() * ppo.epochs());
}
BENCHMARK(BM_PpoUpdate)
    ->ArgNames({"minibatch", "threads", "equivariant", "width"})
    ->Args({128, 1, 0, 64})
    ->Args({512, 1, 0, 64})
    ->Args({1024, 1, 0, 64})
    ->Args({4096, 1, 0, 64})
    ->Args({128, 2, 0, 64})
    ->Args({512, 2, 0, 64})
    ->Args({1024, 2, 0, 64})
    ->Args({4096, 2, 0, 64})
    ->Args({512, 1, 1, 64})
    ->Args({512, 1, 1, 32})
    ->Args({512, 1, 1, 16})
    ->Args({512, 2, 1, 64})
    ->Unit(benchmark::kMillisecond);

// Rollout collection with the Eigen actor (inference for every active agent, every step).
// Arguments: environments, actor kind (0 MLP, 1 PERMUTATION_EQUIVARIANT), actor width.
void BM_Collect(benchmark::State& state) {
  const EnvSpec spec = MakeEnvSpec(ParseExperimentConfig("env { num_processes: 10 }", "bench").env());
  PpoConfig ppo;
  ppo.set_actor(state.range(1) ? PERMUTATION_EQUIVARIANT : MLP);
  for (int l = 0; l < 2; ++l) ppo.add_actor_hidden(static_cast<int>(state.range(2)));
  PpoLearner learner(spec, ValidatedPpoConfig(ppo), 1);
  RolloutCollector collector(spec, static_cast<int>(state.range(0)), 1);
  auto actor = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(learner.ExportActor()));
  int64_t steps = 0;
  for (auto _ : state) steps += collector.Collect(actor, 4096).steps();
  state.SetItemsProcessed(steps);
}
BENCHMARK(BM_Collect)
    ->ArgNames({"envs", "equivariant", "width"})
    ->Args({16, 0, 64})
    ->Args({64, 0, 64})
    ->Args({256, 0, 64})
    ->Args({64, 1, 64})
    ->Args({64, 1, 32})
    ->Args({64, 1, 16})
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace marla

BENCHMARK_MAIN();
