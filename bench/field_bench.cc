// The deployed team (field/): one agent's decision (sample in -> message out: the peers' symbols
// handed over, the policy's action, the symbol resolved; the default Eigen actor or fusion) and
// the rounds per second of a K = 2 team with the field on loopback TCP (field and agents on
// threads of this process, the same code as marla-field and marla-agent). M = 10, LAST_ACTION,
// LEARNED declarations (deploy/configs/independent.textproto's scenario).
#include <benchmark/benchmark.h>

#include <atomic>
#include <future>
#include <memory>
#include <thread>
#include <vector>

#include "comparison/make_policy.h"
#include "env/config.h"
#include "env/vec_env.h"
#include "field/agent.h"
#include "field/field_server.h"
#include "learner/ppo_learner.h"
#include "policies/actor.h"
#include "policies/actor_policy.h"
#include "policies/observation_model.h"

namespace marla {
namespace {

EnvSpec Scenario() {
  return MakeEnvSpec(
      ParseExperimentConfig(
          "env { num_processes: 10 anomaly_mean: 1.0 noise_std: 1.5 sampling_cost: 0.01 "
          "terminal_cost: [0, 1, 2] horizon: 300 messages: LAST_ACTION peer_evidence: false declaration: LEARNED "
          "agent { } agent { } }",
          "bench")
          .env());
}

std::unique_ptr<TeamPolicy> BenchPolicy(const EnvSpec& spec, bool actor) {
  if (!actor) return MakePolicy("fusion:0.9", spec, 1);
  PpoLearner learner(spec, ValidatedPpoConfig(PpoConfig()), 1);  // the default actor, untrained
  auto network = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(learner.ExportActor()));
  return std::make_unique<ActorPolicy>(network, WithObservationModel(spec), /*greedy=*/false, 1, "actor");
}

// Argument: 0 fusion:0.9, 1 the default (permutation-equivariant) Eigen actor.
void BM_AgentDecision(benchmark::State& state) {
  const EnvSpec spec = Scenario();
  auto policy = BenchPolicy(spec, state.range(0) != 0);
  VecEnv env(SpecObservedBy(spec, *policy), 1, 1);
  std::vector<int32_t> actions(2), declarations(2), received(2, kNoMessage);
  Rng noise(7);
  int64_t episode = 0;
  env.BeginAgentEpisode(0, episode);
  for (auto _ : state) {
    received[1] = static_cast<int32_t>(noise.Below(10));  // the peer sampled some process
    env.ReceiveFromPeers(received);
    policy->Act(env, actions, declarations);
    const VecEnv::AgentAction action = env.ResolveAgentAction(actions[0], declarations[0]);
    benchmark::DoNotOptimize(action.symbol);
    env.PlayAgentAction(action, 1.5 * noise.Normal());
    if (!action.sample) env.BeginAgentEpisode(0, ++episode);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_AgentDecision)->ArgNames({"actor"})->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

// 200 episodes of a K = 2 fusion team per iteration; rounds/s is the field's rounds over the
// iteration's wall time.
void BM_DeployedRounds(benchmark::State& state) {
  const EnvSpec spec = Scenario();
  int64_t rounds = 0, bytes = 0, episodes = 0;
  for (auto _ : state) {
    FieldOptions field;
    field.spec = spec;
    field.seed = 1001;
    field.episodes = 200;
    std::promise<std::string> bound;
    auto endpoint = bound.get_future();
    field.on_bound = [&bound](const std::string& e) { bound.set_value(e); };
    FieldReport report;
    std::thread field_thread([&] { report = RunField(field); });
    const std::string field_endpoint = endpoint.get();
    std::vector<std::unique_ptr<TeamPolicy>> policies;
    std::vector<AgentOptions> options(2);
    std::vector<AgentReport> agent_reports(2);
    std::vector<std::thread> agents;
    for (int k = 0; k < 2; ++k) {
      options[k].spec = spec;
      options[k].agent = k;
      options[k].seed = 1001;
      options[k].field = field_endpoint;
      policies.push_back(MakePolicy("fusion:0.9", spec, 1001));
    }
    for (int k = 0; k < 2; ++k) agents.emplace_back([&, k] { agent_reports[k] = RunAgent(options[k], *policies[k]); });
    for (std::thread& t : agents) t.join();
    field_thread.join();
    rounds += report.rounds;
    episodes += report.episodes;
    for (const AgentReport& a : agent_reports) bytes += a.bytes_sent;
  }
  state.counters["rounds_per_s"] = benchmark::Counter(static_cast<double>(rounds), benchmark::Counter::kIsRate);
  state.counters["peer_bytes_per_episode"] = static_cast<double>(bytes) / static_cast<double>(episodes);
  state.counters["scheme_bits_per_message"] = spec.message_bits();
}
BENCHMARK(BM_DeployedRounds)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(5);

}  // namespace
}  // namespace marla

BENCHMARK_MAIN();
