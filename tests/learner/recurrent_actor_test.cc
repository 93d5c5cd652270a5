// The recurrent actor (ActorKind RECURRENT_EQUIVARIANT): the Eigen and LibTorch networks agree
// over whole episodes, the state is carried where the actor acts (ActorPolicy, the batch
// check, the learner), and the learner's truncated chunks start from the state the full episode
// reaches there.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "batch_check/trajectory_check.h"
#include "env/config.h"
#include "learner/ppo_learner.h"
#include "learner/torch_actor.h"
#include "policies/actor.h"
#include "policies/actor_policy.h"
#include "policies/observation_model.h"
#include "rollout_worker/collector.h"
#include "tests/test_util.h"
#include "wire/wire.h"

namespace marla {
namespace {

using marla::testing::SpecFromText;

PpoConfig RecurrentConfig(std::vector<int> hidden) {
  PpoConfig ppo;
  ppo.set_actor(RECURRENT_EQUIVARIANT);
  for (int h : hidden) ppo.add_actor_hidden(h);
  ppo.set_orthogonal_init(false);  // LibTorch's default init: larger weights, a harder test
  return ppo;
}

struct Trajectories {
  std::vector<float> obs;
  std::vector<uint8_t> last;
  std::vector<int64_t> lengths;
};

// Random observations in trajectories of 1 to 40 steps.
Trajectories RandomTrajectories(int observation_size, int count, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal(0.0f, 2.0f);
  std::uniform_int_distribution<int> length(1, 40);
  Trajectories t;
  for (int j = 0; j < count; ++j) {
    const int n = length(rng);
    t.lengths.push_back(n);
    for (int i = 0; i < n; ++i) {
      for (int o = 0; o < observation_size; ++o) t.obs.push_back(normal(rng));
      t.last.push_back(i + 1 == n);
    }
  }
  return t;
}

TEST(RecurrentActorTest, EigenAndLibTorchAgreeOverWholeEpisodes) {
  for (const std::vector<int>& hidden : {std::vector<int>{64, 32}, std::vector<int>{16}})
    for (const char* env : {"num_processes: 10", "num_processes: 6 num_agents: 3 declaration: LEARNED",
                            "num_processes: 5 peer_evidence: false peer_sample_counts: true",
                            "num_processes: 5 messages: LEARNED_SYMBOLS symbol_bits: 2",
                            "num_processes: 3 num_agents: 3 messages: LEARNED_SYMBOLS symbol_bits: 3",
                            "num_processes: 3 num_agents: 3 messages: LEARNED_SYMBOLS symbol_bits: 3 "
                            "peer_sample_counts: true own_last_sample: true"}) {
      SCOPED_TRACE(std::string(env) + " hidden " + std::to_string(hidden.size()));
      const EnvSpec spec = SpecFromText(env);
      PpoLearner learner(spec, ValidatedPpoConfig(RecurrentConfig(hidden)), 5);
      const ActorNetwork eigen = ActorNetwork::FromProto(learner.ExportActor());
      ASSERT_TRUE(eigen.recurrent());
      ASSERT_EQ(eigen.memory_size(), spec.num_processes * hidden[0]);
      const Trajectories t = RandomTrajectories(spec.observation_size(), 12, 3);
      const int rows = static_cast<int>(t.last.size());
      const std::vector<float> torch_logits = learner.ActorLogits(t.obs, rows, t.last);
      const int a = spec.num_actions(), o = spec.observation_size();
      ASSERT_EQ(torch_logits.size(), static_cast<size_t>(rows) * a);
      // Eigen, one step at a time, each trajectory carrying its own state.
      std::vector<float> memory(eigen.memory_size());
      ActorNetwork::RowMatrix logits, fresh_logits;
      double largest_memory_effect = 0;
      for (int r = 0; r < rows; ++r) {
        if (r == 0 || t.last[r - 1]) std::fill(memory.begin(), memory.end(), 0.0f);
        eigen.Logits(&t.obs[static_cast<size_t>(r) * o], 1, logits, memory.data());
        for (int i = 0; i < a; ++i) ASSERT_NEAR(logits(0, i), torch_logits[r * a + i], 1e-5) << "row " << r;
        std::vector<float> zeros(eigen.memory_size(), 0.0f);
        eigen.Logits(&t.obs[static_cast<size_t>(r) * o], 1, fresh_logits, zeros.data());
        for (int i = 0; i < a; ++i) {
          largest_memory_effect = std::max<double>(largest_memory_effect, std::abs(fresh_logits(0, i) - logits(0, i)));
        }
      }
      EXPECT_GT(largest_memory_effect, 1e-3) << "the state changed no logit: the memory is not read";
    }
}

// With the default (orthogonal) initialisation the state starts at zero and stays there until
// training moves the GRU: the untrained actor is the feed-forward one, whatever it saw before.
TEST(RecurrentActorTest, TheUntrainedActorDoesNotYetUseItsMemory) {
  const EnvSpec spec = SpecFromText("num_processes: 6 num_agents: 3 declaration: LEARNED");
  PpoConfig ppo;
  ppo.set_actor(RECURRENT_EQUIVARIANT);
  PpoLearner learner(spec, ValidatedPpoConfig(ppo), 5);
  const Trajectories t = RandomTrajectories(spec.observation_size(), 6, 8);
  const int rows = static_cast<int>(t.last.size());
  const std::vector<float> with_history = learner.ActorLogits(t.obs, rows, t.last);
  const std::vector<float> fresh = learner.ActorLogits(t.obs, rows);  // every row a first step
  for (size_t i = 0; i < fresh.size(); ++i) ASSERT_NEAR(with_history[i], fresh[i], 1e-6) << i;
  // One update later the history matters.
  const EnvSpec observed = WithObservationModel(SpecFromText("num_processes: 6"));
  PpoConfig config = ppo;
  config.set_batch_steps(2000);
  PpoLearner trained(observed, ValidatedPpoConfig(config), 5);
  RolloutCollector collector(observed, 16, 9);
  const TrajectoryBatch batch =
      collector.Collect(std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(trained.ExportActor())), 2000);
  trained.Update(batch, 0);
  const int n = static_cast<int>(batch.steps());
  const std::vector<float> after = trained.ActorLogits(batch.observation, n, batch.last);
  const std::vector<float> after_fresh = trained.ActorLogits(batch.observation, n);
  double largest = 0;
  for (size_t i = 0; i < after.size(); ++i) largest = std::max<double>(largest, std::abs(after[i] - after_fresh[i]));
  EXPECT_GT(largest, 1e-6);
}

TEST(RecurrentActorTest, TheLibTorchChunksStartFromTheStateTheWholeEpisodeReachesThere) {
  const EnvSpec spec = SpecFromText("num_processes: 6 num_agents: 3 declaration: LEARNED");
  const PpoConfig ppo = ValidatedPpoConfig(RecurrentConfig({32, 32}));
  torch::manual_seed(1);
  TorchActor actor(spec, ppo);
  const Trajectories t = RandomTrajectories(spec.observation_size(), 9, 4);
  const int64_t rows = static_cast<int64_t>(t.last.size());
  torch::NoGradGuard no_grad;
  const auto obs = torch::from_blob(const_cast<float*>(t.obs.data()), {rows, spec.observation_size()}).clone();
  const ActorInputs inputs = actor->Prepare(obs);
  torch::Tensor before;  // the state before each chunk of 5 steps
  const auto whole = actor->ForwardSequences(inputs, SequenceLayout::FromLengths(t.lengths), {}, 5, &before);
  // Chunks of 5 steps, taken in reverse order, each from the state before its first row.
  std::vector<int64_t> chunk_rows, chunk_lengths, chunk_firsts;
  int64_t start = 0;
  for (const int64_t length : t.lengths) {
    for (int64_t at = 0; at < length; at += 5) {
      chunk_firsts.push_back(start + at);
      chunk_lengths.push_back(std::min<int64_t>(5, length - at));
    }
    start += length;
  }
  std::vector<int64_t> order(chunk_firsts.size()), rows_in_order, lengths_in_order;
  for (size_t c = 0; c < order.size(); ++c) order[c] = static_cast<int64_t>(order.size() - 1 - c);
  for (const int64_t c : order) {
    for (int64_t i = 0; i < chunk_lengths[c]; ++i) rows_in_order.push_back(chunk_firsts[c] + i);
    lengths_in_order.push_back(chunk_lengths[c]);
  }
  ASSERT_GT(order.size(), t.lengths.size());  // some trajectory was cut
  ASSERT_EQ(before.size(0), static_cast<int64_t>(order.size()));
  const auto index = torch::tensor(rows_in_order, torch::kInt64);
  const auto chunked = actor->ForwardSequences(inputs.Rows(index), SequenceLayout::FromLengths(lengths_in_order),
                                               before.index_select(0, torch::tensor(order, torch::kInt64)));
  EXPECT_LT((chunked - whole.index_select(0, index)).abs().max().item<double>(), 1e-5);
  // From zeros instead, the cut chunks would not agree: the state is what carries over.
  const auto from_zero = actor->ForwardSequences(inputs.Rows(index), SequenceLayout::FromLengths(lengths_in_order), {});
  EXPECT_GT((from_zero - whole.index_select(0, index)).abs().max().item<double>(), 1e-4);
}

TEST(RecurrentActorTest, RolloutsTheLearnerAndTheBatchCheckCarryTheSameState) {
  // In the second scenario symbols are chosen after the sample: each is a step the state runs through.
  for (const char* scenario : {"num_processes: 6",
                               "num_processes: 6 messages: LEARNED_SYMBOLS symbol_bits: 3 "
                               "own_last_sample: true symbols_after_sample: true"}) {
    SCOPED_TRACE(scenario);
    const EnvSpec spec = WithObservationModel(SpecFromText(scenario));
    PpoConfig config = RecurrentConfig({32, 32});
    config.set_batch_steps(2000);
    config.set_minibatch(256);
    config.set_epochs(2);
    PpoLearner learner(spec, ValidatedPpoConfig(config), 7);
    auto actor = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(learner.ExportActor()));
    RolloutCollector collector(spec, 16, 9);
    const TrajectoryBatch batch = collector.Collect(actor, 2000);
    const int64_t n = batch.steps();
    const int a = spec.num_actions();
    // The learner's LibTorch actor gives the log-probabilities the rollout played.
    const std::vector<float> torch_logits = learner.ActorLogits(batch.observation, static_cast<int>(n), batch.last);
    for (int64_t i = 0; i < n; ++i) {
      ASSERT_NEAR(LegalLogProb(&torch_logits[i * a], &batch.legal[i * a], a, batch.action[i]), batch.log_prob[i], 1e-4)
          << "step " << i;
    }
    // The batch check accepts them, every step or a fraction of the trajectories ...
    const TrajectoryData data = ToWire(batch, 0);
    EXPECT_FALSE(CheckBehaviourLogProbs(data, *actor, 1.0, 0).has_value());
    EXPECT_FALSE(CheckBehaviourLogProbs(data, *actor, 0.2, 3).has_value());
    // ... and read as if every step started an episode they would not be the behaviour's.
    std::vector<float> stateless;
    const std::vector<uint8_t> every_step_last(static_cast<size_t>(n), 1);
    BehaviourLogProbs(*actor, batch.observation.data(), batch.legal.data(), batch.action.data(), n, stateless,
                      every_step_last.data());
    double largest = 0;
    for (int64_t i = 0; i < n; ++i) largest = std::max<double>(largest, std::abs(stateless[i] - batch.log_prob[i]));
    EXPECT_GT(largest, 1e-2);
    // A forged observation early in a trajectory is caught, even when only its last step is off
    // by more than the tolerance: the audit replays the whole trajectory.
    TrajectoryData forged = data;
    forged.set_observation(0, forged.observation(0) + 0.5f);
    EXPECT_TRUE(CheckBehaviourLogProbs(forged, *actor, 1.0, 0).has_value());
    // An update trains on whole chunks and gives weights the Eigen actor loads.
    const UpdateStats stats = learner.Update(batch, static_cast<uint64_t>(n));
    EXPECT_TRUE(std::isfinite(stats.policy_loss) && std::isfinite(stats.kl));
    EXPECT_EQ(stats.skipped_minibatches, 0);
    const ActorNetwork trained = ActorNetwork::FromProto(learner.ExportActor());
    EXPECT_TRUE(trained.recurrent());
  }
}

TEST(RecurrentActorTest, TheConfigRefusesWhatTheRecurrentActorCannotDo) {
  PpoConfig ppo = RecurrentConfig({32});
  ppo.set_warm_start("aif:0.9");
  try {
    ValidatedPpoConfig(ppo);
    ADD_FAILURE() << "a warm start of a recurrent actor was accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("ppo.warm_start"), std::string::npos) << e.what();
  }
  ppo.set_warm_start("none");
  EXPECT_NO_THROW(ValidatedPpoConfig(ppo));
  ppo.set_recurrent_chunk(0);
  EXPECT_THROW(ValidatedPpoConfig(ppo), ConfigError);
  // Weights of a recurrent kind without the GRU (or the GRU on another kind) are refused.
  const EnvSpec spec = SpecFromText("num_processes: 4");
  PpoLearner learner(spec, ValidatedPpoConfig(RecurrentConfig({8})), 1);
  ActorWeights bad = learner.ExportActor();
  bad.clear_memory_hidden();
  EXPECT_THROW(ActorNetwork::FromProto(bad), WeightsError);
  bad = learner.ExportActor();
  bad.set_kind(PERMUTATION_EQUIVARIANT);
  EXPECT_THROW(ActorNetwork::FromProto(bad), WeightsError);
  bad = learner.ExportActor();
  bad.mutable_memory_input()->set_outputs(9);
  EXPECT_THROW(ActorNetwork::FromProto(bad), WeightsError);
}

}  // namespace
}  // namespace marla
