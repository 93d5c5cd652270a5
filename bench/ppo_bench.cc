// One PPO update (M = 10, K = 2, LAST_ACTION without peer evidence, the layout docs/performance.md
// was measured on; the critic 64-64 tanh) on a 4096-step batch
// from real rollouts: items_per_second = samples x epochs per second. Arguments: minibatch size,
// torch threads, actor kind (0 MLP, 1 PERMUTATION_EQUIVARIANT), actor width (both layers).
#include <benchmark/benchmark.h>
#include <torch/torch.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "batch_check/trajectory_check.h"
#include "env/config.h"
#include "learner/data_parallel.h"
#include "learner/fused_ops.h"
#include "learner/ppo_learner.h"
#include "learner/ppo_loss.h"
#include "policies/actor.h"
#include "policies/dense_kernels.h"
#include "policies/observation_model.h"
#include "rollout_worker/collector.h"
#include "wire/wire.h"

namespace marla {
namespace {

void BM_PpoUpdate(benchmark::State& state) {
  const EnvSpec spec =
      MakeEnvSpec(ParseExperimentConfig("env { num_processes: 10 peer_evidence: false }", "bench").env());
  PpoConfig ppo;
  ppo.set_minibatch(static_cast<int>(state.range(0)));
  ppo.set_num_threads(static_cast<int>(state.range(1)));
  ppo.set_actor(state.range(2) ? PERMUTATION_EQUIVARIANT : MLP);
  for (int l = 0; l < 2; ++l) ppo.add_actor_hidden(static_cast<int>(state.range(3)));
  ppo.set_epochs(4);
  ppo = ValidatedPpoConfig(ppo);
  PpoLearner learner(spec, ppo, 1);
  RolloutCollector collector(WithObservationModel(spec), 64, 1);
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

// One update exactly as deploy/configs/independent.textproto makes it: the default scenario (M = 10, K = 2,
// LAST_ACTION with the peer evidence, LEARNED declarations) and every PPO default (the equivariant actor 32-32, 10
// epochs, minibatches of 512), on a batch of ppo.batch_steps agent-steps from real rollouts of
// the untrained actor. items = agent-steps of the batch (not multiplied by the epochs), so
// items_per_second is the training rate the update alone would allow.
void BenchUpdate(benchmark::State& state, const ExperimentConfig& config) {
  const EnvSpec spec = WithObservationModel(MakeEnvSpec(config.env()));
  const PpoConfig ppo = ValidatedPpoConfig(config.ppo());
  PpoLearner learner(spec, ppo, 1);
  RolloutCollector collector(spec, ppo.rollout_envs(), 1);
  auto actor = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(learner.ExportActor()));
  const TrajectoryBatch batch = collector.Collect(actor, ppo.batch_steps());
  for (auto _ : state) learner.Update(batch, 0);
  state.SetItemsProcessed(state.iterations() * batch.steps());
}
void BM_PpoUpdateDefault(benchmark::State& state) {
  BenchUpdate(state, ParseExperimentConfig("env { declaration: LEARNED }", "bench"));
}
BENCHMARK(BM_PpoUpdateDefault)->Unit(benchmark::kMillisecond);

// One update of deploy/configs/independent-echo.textproto's settings (echo-aware peer evidence,
// batches of 16,000 agent-steps, minibatches of 2,048, 4 epochs) on rollouts of the untrained
// actor, with argument 0 its PERMUTATION_EQUIVARIANT actor, 1 the RECURRENT_EQUIVARIANT one of
// the same widths (chunks of ppo.recurrent_chunk = argument 1 steps). Then the batch check with
// every log-probability audited, as marla-learner runs it on each batch. items = agent-steps.
ExperimentConfig EchoConfig(bool recurrent, int chunk) {
  ExperimentConfig config = ParseExperimentConfig(
      "env { declaration: LEARNED peer_evidence_echo: true } ppo { batch_steps: 16000 minibatch: 2048 epochs: 4 }",
      "bench");
  if (recurrent) config.mutable_ppo()->set_actor(RECURRENT_EQUIVARIANT);
  config.mutable_ppo()->set_recurrent_chunk(chunk);
  return config;
}
void BM_PpoUpdateEcho(benchmark::State& state) {
  BenchUpdate(state, EchoConfig(state.range(0) == 1, static_cast<int>(state.range(1))));
}
BENCHMARK(BM_PpoUpdateEcho)
    ->ArgNames({"recurrent", "chunk"})
    ->Args({0, 16})
    ->Args({1, 16})
    ->Args({1, 8})
    ->Unit(benchmark::kMillisecond);
void BM_CheckBatchEcho(benchmark::State& state) {
  const ExperimentConfig config = EchoConfig(state.range(0) == 1, 16);
  const EnvSpec spec = WithObservationModel(MakeEnvSpec(config.env()));
  PpoLearner learner(spec, ValidatedPpoConfig(config.ppo()), 1);
  const ActorNetwork actor = ActorNetwork::FromProto(learner.ExportActor());
  RolloutCollector collector(spec, 64, 1);
  const TrajectoryData data = ToWire(collector.Collect(std::make_shared<const ActorNetwork>(actor), 16000), 0);
  BatchContext context;
  context.behaviour = &actor;
  for (auto _ : state) {
    const auto refusal = CheckTrajectoryData(data, spec, context);
    if (refusal) state.SkipWithError(refusal->detail.c_str());
  }
  state.SetItemsProcessed(state.iterations() * data.action_size());
}
BENCHMARK(BM_CheckBatchEcho)->ArgNames({"recurrent"})->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);

// The PPO loss of one minibatch under LEARNED_SYMBOLS (20 base actions, as M = 10 with LEARNED
// declarations; 2^bits symbols; 2,048 rows, a tenth of the base actions illegal), forward and
// backward from the actor's two heads' logits: argument factored 0, on the joint logits
// (ActionLogits::Joint, with the joint mask and old policy); 1, on the two factors, what
// PpoLearner does for the equivariant actor. items = rows.
void BM_PpoLossSymbols(benchmark::State& state) {
  torch::set_num_threads(1);
  torch::manual_seed(1);
  const int64_t n = 2048, a = 20, s = int64_t{1} << state.range(0);
  const bool factored = state.range(1) == 1;
  const auto base = torch::randn({n, a}).requires_grad_(), symbols = torch::randn({n, s}).requires_grad_();
  const auto legal = torch::rand({n, a}) > 0.1;
  legal.select(1, a - 1).fill_(true);
  const auto actions = torch::randint(s, {n}, torch::kInt64) * a + (a - 1);
  const ActionLogits before{base.detach() + torch::randn({n, a}) * 0.1, symbols.detach() + torch::randn({n, s}) * 0.1};
  const auto joint_legal = legal.repeat({1, s});
  const OldPolicy old = factored ? OldPolicy::FromLogits(before, legal)
                                 : OldPolicy::FromMaskedLogits(MaskLogits(before.Joint(), joint_legal));
  const auto behaviour = torch::full({n}, -std::log(static_cast<float>(s))), advantages = torch::randn({n});
  for (auto _ : state) {
    const ActionLogits now{base, symbols};
    const PpoLossTerms t = factored
                               ? ComputePpoLoss(now, legal, old, actions, behaviour, advantages, 0.2)
                               : ComputePpoLoss(now.Joint(), joint_legal, old, actions, behaviour, advantages, 0.2);
    const auto grads = torch::autograd::grad({t.surrogate + 0.2 * t.kl}, {base, symbols});
    benchmark::DoNotOptimize(grads[1].data_ptr<float>());
  }
  state.SetItemsProcessed(state.iterations() * n);
}
BENCHMARK(BM_PpoLossSymbols)
    ->ArgNames({"bits", "factored"})
    ->Args({5, 0})
    ->Args({5, 1})
    ->Args({8, 0})
    ->Args({8, 1})
    ->Unit(benchmark::kMillisecond);

// One update of the bits-quick suite's learned-symbols cells (deploy/experiments/bits-quick.textproto:
// M = 10, LEARNED declarations, peer_sample_counts and own_last_sample, batches of 16,000
// agent-steps, minibatches of 2,048, 4 epochs) with 2^bits symbols, on rollouts of the untrained
// actor. items = agent-steps.
void BM_PpoUpdateSymbols(benchmark::State& state) {
  BenchUpdate(state, ParseExperimentConfig("env { declaration: LEARNED messages: LEARNED_SYMBOLS symbol_bits: " +
                                               std::to_string(state.range(0)) +
                                               " peer_sample_counts: true own_last_sample: true } "
                                               "ppo { batch_steps: 16000 minibatch: 2048 epochs: 4 }",
                                           "bench"));
}
BENCHMARK(BM_PpoUpdateSymbols)->ArgNames({"bits"})->Arg(5)->Arg(8)->Unit(benchmark::kMillisecond);

// The default actor's layers alone (two per-process tanh layers of width 32 and the 2-wide
// output layer of LEARNED declarations, M = 10, a minibatch of 512), forward and backward:
// argument 0, the plain LibTorch expressions (one pass per small op, torch::tanh, torch::amax);
// 1, the fused functions of learner/fused_ops.h that the actor uses. items = samples.
void BM_ActorLayers(benchmark::State& state) {
  torch::set_num_threads(1);
  torch::manual_seed(1);
  const int64_t b = 512, m = 10, f = 4, g = 3, h = 32;
  const auto own = torch::rand({b, m, f}), global = torch::rand({b, g});
  const auto context = torch::cat({own.mean(1), global}, 1);
  auto param = [](int64_t rows, int64_t cols) { return (torch::randn({rows, cols}) * 0.3).requires_grad_(); };
  const auto w1 = param(h, f + f + g), w2 = param(h, 3 * h), w3 = param(2, 3 * h);
  const auto b1 = param(1, h).view({h}), b2 = param(1, h).view({h}), b3 = param(1, 2).view({2});
  const auto upstream = torch::randn({b, m, 2});
  const bool fused = state.range(0) == 1;
  auto plain_linear = [](const torch::Tensor& x, const torch::Tensor& c, const torch::Tensor& w,
                         const torch::Tensor& bias) {
    const int64_t width = x.size(2);
    return torch::matmul(x, w.slice(1, 0, width).t()) + torch::addmm(bias, c, w.slice(1, width).t()).unsqueeze(1);
  };
  auto plain_layer = [&](const torch::Tensor& x, const torch::Tensor& c, const torch::Tensor& w,
                         const torch::Tensor& bias) {
    const auto y = torch::tanh(plain_linear(x, c, w, bias));
    return PerProcessLayerOutput{y, torch::cat({y.mean(1), y.amax(1)}, 1)};
  };
  for (auto _ : state) {
    torch::Tensor head;
    if (fused) {
      const auto l1 = PerProcessTanhLayer(own, context, w1, b1);
      const auto l2 = PerProcessTanhLayer(l1.hidden, l1.pooled, w2, b2);
      head = PerProcessLinear(l2.hidden, l2.pooled, w3, b3);
    } else {
      const auto l1 = plain_layer(own, context, w1, b1);
      const auto l2 = plain_layer(l1.hidden, l1.pooled, w2, b2);
      head = plain_linear(l2.hidden, l2.pooled, w3, b3);
    }
    const auto grads = torch::autograd::grad({(head * upstream).sum()}, {w1, w2, w3, b1, b2, b3});
    benchmark::DoNotOptimize(grads[0].data_ptr<float>());
  }
  state.SetItemsProcessed(state.iterations() * b);
}
BENCHMARK(BM_ActorLayers)->ArgNames({"fused"})->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

// One PPO update of the default actor (as BM_PpoUpdate: 4 epochs, minibatch as given) shared by
// `ranks` data-parallel learner ranks (learner/data_parallel.h), each a thread of this process
// with one torch thread, joined over a FileStore: items_per_second = samples x epochs per
// second of the whole group. On this machine's 2 cores, ranks 1 against 2 is the speed-up the
// update can get from data parallelism here.
void BM_PpoUpdateRanks(benchmark::State& state) {
  const int ranks = static_cast<int>(state.range(0));
  const int minibatch = static_cast<int>(state.range(1));
  const EnvSpec spec =
      MakeEnvSpec(ParseExperimentConfig("env { num_processes: 10 peer_evidence: false }", "bench").env());
  PpoConfig ppo;
  ppo.set_minibatch(minibatch);
  ppo.set_epochs(4);
  ppo = ValidatedPpoConfig(ppo);
  std::vector<std::unique_ptr<PpoLearner>> learners;
  for (int r = 0; r < ranks; ++r) learners.push_back(std::make_unique<PpoLearner>(spec, ppo, 1));
  RolloutCollector collector(WithObservationModel(spec), 64, 1);
  auto actor = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(learners[0]->ExportActor()));
  const TrajectoryBatch batch = collector.Collect(actor, 4096);
  const std::string store = "/tmp/marla-bench-ranks-" + std::to_string(getpid());
  std::remove(store.c_str());
  std::vector<std::unique_ptr<DataParallelGroup>> groups(ranks);
  std::vector<std::thread> joining;
  for (int r = 0; r < ranks && ranks > 1; ++r) {
    joining.emplace_back([&, r] {
      groups[r] = DataParallelGroup::Join("file:" + store, r, ranks, std::chrono::milliseconds(60000));
      learners[r]->SetDataParallel(groups[r].get());
    });
  }
  for (auto& t : joining) t.join();
  for (auto _ : state) {
    std::vector<std::thread> others;
    for (int r = 1; r < ranks; ++r) others.emplace_back([&, r] { learners[r]->Update(batch, 0); });
    learners[0]->Update(batch, 0);
    for (auto& t : others) t.join();
  }
  std::remove(store.c_str());
  state.SetItemsProcessed(state.iterations() * batch.steps() * ppo.epochs());
}
BENCHMARK(BM_PpoUpdateRanks)
    ->ArgNames({"ranks", "minibatch"})
    ->Args({1, 512})
    ->Args({2, 512})
    ->Args({1, 4096})
    ->Args({2, 4096})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// Rollout collection with the Eigen actor (inference for every active agent, every step).
// Arguments: environments, actor kind (0 MLP, 1 PERMUTATION_EQUIVARIANT), actor width.
void BM_Collect(benchmark::State& state) {
  const EnvSpec spec =
      MakeEnvSpec(ParseExperimentConfig("env { num_processes: 10 peer_evidence: false }", "bench").env());
  PpoConfig ppo;
  ppo.set_actor(state.range(1) ? PERMUTATION_EQUIVARIANT : MLP);
  for (int l = 0; l < 2; ++l) ppo.add_actor_hidden(static_cast<int>(state.range(2)));
  PpoLearner learner(spec, ValidatedPpoConfig(ppo), 1);
  RolloutCollector collector(WithObservationModel(spec), static_cast<int>(state.range(0)), 1);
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

// What the learner's batch check costs per agent-step on a real batch of the default scenario
// (M = 10, K = 2, peer evidence, the default equivariant actor): the value checks alone
// (audit 0) and with every behaviour log-probability recomputed (audit 1), as ingest_bench's
// learner runs them, without the sockets; with the actor's kernels for the instruction set
// `kernels` (0 baseline x86-64, 1 AVX2, 2 AVX-512; policies/dense_kernels.h, capped at the
// CPU's).
void BM_CheckBatch(benchmark::State& state) {
  UseKernelLevel(static_cast<KernelLevel>(state.range(1)));
  state.SetLabel(KernelLevelName(ActiveKernelLevel()));
  const ExperimentConfig config = ParseExperimentConfig("env { }", "bench");
  const EnvSpec spec = WithObservationModel(MakeEnvSpec(config.env()));
  PpoLearner learner(spec, ValidatedPpoConfig(config.ppo()), 1);
  const ActorNetwork actor = ActorNetwork::FromProto(learner.ExportActor());
  RolloutCollector collector(spec, 64, 1);
  const TrajectoryData data = ToWire(collector.Collect(std::make_shared<const ActorNetwork>(actor), 4096), 0);
  BatchContext context;
  context.behaviour = state.range(0) ? &actor : nullptr;
  for (auto _ : state) {
    const auto refusal = CheckTrajectoryData(data, spec, context);
    if (refusal) state.SkipWithError(refusal->detail.c_str());
  }
  state.SetItemsProcessed(state.iterations() * data.action_size());
  UseKernelLevel(SupportedKernelLevel());
}
BENCHMARK(BM_CheckBatch)
    ->ArgNames({"audit", "kernels"})
    ->Args({0, 2})
    ->Args({1, 0})
    ->Args({1, 1})
    ->Args({1, 2})
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace marla

BENCHMARK_MAIN();
