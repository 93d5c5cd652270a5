// One PPO update (default 64-64 tanh networks, M = 10, K = 2, LAST_ACTION) on a 4096-step batch
// from real rollouts: items_per_second = samples x epochs per second. Arguments: minibatch size,
// torch threads.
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
    ->ArgNames({"minibatch", "threads"})
    ->Args({128, 1})->Args({512, 1})->Args({1024, 1})->Args({4096, 1})
    ->Args({128, 2})->Args({512, 2})->Args({1024, 2})->Args({4096, 2})
    ->Unit(benchmark::kMillisecond);

// Rollout collection with the Eigen actor (inference for every active agent, every step).
void BM_Collect(benchmark::State& state) {
  const EnvSpec spec = MakeEnvSpec(ParseExperimentConfig("env { num_processes: 10 }", "bench").env());
  PpoLearner learner(spec, ValidatedPpoConfig(PpoConfig()), 1);
  RolloutCollector collector(spec, static_cast<int>(state.range(0)), 1);
  auto actor = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(learner.ExportActor()));
  int64_t steps = 0;
  for (auto _ : state) steps += collector.Collect(actor, 4096).steps();
  state.SetItemsProcessed(steps);
}
BENCHMARK(BM_Collect)->Arg(16)->Arg(64)->Arg(256)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace marla

BENCHMARK_MAIN();
