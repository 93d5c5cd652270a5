#include "policies/actor_average.h"

#include <gtest/gtest.h>

#include <cstring>
#include <vector>

#include "env/config.h"
#include "policies/actor.h"
#include "tests/random_actor.h"
#include "tests/test_util.h"

namespace marla {
namespace {

constexpr const char* kEnv =
    "num_processes: 6 anomaly_mean: 1 noise_std: 1.5 sampling_cost: 0.01 horizon: 300 messages: LAST_ACTION "
    "agent { } agent { }";

std::vector<float> Floats(const std::string& bytes) {
  std::vector<float> values(bytes.size() / sizeof(float));
  std::memcpy(values.data(), bytes.data(), bytes.size());
  return values;
}

TEST(ActorAverageTest, EveryWeightAndBiasIsTheMeanOfTheActors) {
  const EnvSpec spec = testing::SpecFromText(kEnv);
  std::vector<ActorWeights> actors;
  for (uint64_t seed : {1, 2, 3}) {
    actors.push_back(testing::RandomRecurrentActor(spec, seed, /*scale=*/2.0, /*stop_bias=*/-1.0f));
    actors.back().set_policy_version(10 * seed);
  }
  const ActorWeights average = AverageActorWeights(actors);
  EXPECT_EQ(average.policy_version(), 30u);
  auto check = [&](auto layer_of) {
    const std::vector<float> mean = Floats(layer_of(average).weight());
    ASSERT_EQ(mean.size(), Floats(layer_of(actors[0]).weight()).size());
    for (size_t i = 0; i < mean.size(); ++i) {
      double sum = 0;
      for (const ActorWeights& actor : actors) sum += Floats(layer_of(actor).weight())[i];
      ASSERT_NEAR(mean[i], sum / 3, 1e-6) << "weight " << i;
    }
    const std::vector<float> bias = Floats(layer_of(average).bias());
    for (size_t i = 0; i < bias.size(); ++i) {
      double sum = 0;
      for (const ActorWeights& actor : actors) sum += Floats(layer_of(actor).bias())[i];
      ASSERT_NEAR(bias[i], sum / 3, 1e-6) << "bias " << i;
    }
  };
  check([](const ActorWeights& a) -> const DenseLayer& { return a.layer(0); });
  check([](const ActorWeights& a) -> const DenseLayer& { return a.layer(1); });
  check([](const ActorWeights& a) -> const DenseLayer& { return a.stop_head(); });
  check([](const ActorWeights& a) -> const DenseLayer& { return a.memory_input(); });
  check([](const ActorWeights& a) -> const DenseLayer& { return a.memory_hidden(); });
  EXPECT_NO_THROW(ActorNetwork::FromProto(average));
}

TEST(ActorAverageTest, TheMeanOfOneActorPlaysAsIt) {
  const EnvSpec spec = testing::SpecFromText(kEnv);
  const ActorWeights actor = testing::RandomLinearActor(spec, 7, 3.0, -2.0f);
  const ActorWeights average = AverageActorWeights({actor, actor});
  std::vector<float> obs(spec.observation_size());
  for (size_t i = 0; i < obs.size(); ++i) obs[i] = static_cast<float>(i % 5) * 0.2f;
  ActorNetwork::RowMatrix expected, got;
  ActorNetwork::FromProto(actor).Logits(obs.data(), 1, expected);
  ActorNetwork::FromProto(average).Logits(obs.data(), 1, got);
  ASSERT_EQ(got.cols(), expected.cols());
  for (int a = 0; a < got.cols(); ++a) EXPECT_FLOAT_EQ(got(0, a), expected(0, a)) << "action " << a;
}

TEST(ActorAverageTest, ActorsOfAnotherShapeOrOptionAreRefusedByIndex) {
  const EnvSpec spec = testing::SpecFromText(kEnv);
  const ActorWeights actor = testing::RandomRecurrentActor(spec, 1, 2.0, -1.0f);
  const ActorWeights wider = testing::RandomRecurrentActor(spec, 1, 2.0, -1.0f, /*units=*/12);
  try {
    AverageActorWeights({actor, actor, wider});
    FAIL() << "a wider actor was averaged";
  } catch (const WeightsError& e) {
    EXPECT_NE(std::string(e.what()).find("actor 2: layer 0 is 12x"), std::string::npos) << e.what();
  }
  ActorWeights tanh_head = actor;
  tanh_head.mutable_layer(1)->set_activation(DenseLayer::TANH);
  EXPECT_THROW(AverageActorWeights({actor, tanh_head}), WeightsError);
  ActorWeights evidence = actor;
  evidence.set_peer_sample_counts(!actor.peer_sample_counts());
  EXPECT_THROW(AverageActorWeights({actor, evidence}), WeightsError);  // sizes or options differ
  ActorWeights broken = actor;
  broken.mutable_layer(0)->mutable_bias()->resize(3);
  EXPECT_THROW(AverageActorWeights({actor, broken}), WeightsError);
  EXPECT_THROW(AverageActorWeights({}), std::invalid_argument);
}

Checkpoint CheckpointOf(const std::string& env, const ActorWeights& actor, uint64_t updates) {
  Checkpoint checkpoint;
  *checkpoint.mutable_config() = ParseExperimentConfig("env { " + env + " }", "<test>");
  *checkpoint.mutable_actor() = actor;
  checkpoint.set_updates(updates);
  checkpoint.set_agent_steps(1000 * updates);
  checkpoint.set_actor_module("torch bytes");
  return checkpoint;
}

TEST(ActorAverageTest, ACheckpointAverageKeepsTheNewestCountersAndNoTrainingState) {
  const EnvSpec spec = testing::SpecFromText(kEnv);
  const Checkpoint old = CheckpointOf(kEnv, testing::RandomLinearActor(spec, 1, 3.0, -2.0f), 8);
  const Checkpoint newest = CheckpointOf(kEnv, testing::RandomLinearActor(spec, 2, 3.0, -2.0f), 16);
  const Checkpoint average = AverageCheckpoints({{"newest", newest}, {"old", old}});
  EXPECT_EQ(average.updates(), 16u);
  EXPECT_EQ(average.agent_steps(), 16000u);
  EXPECT_FALSE(average.has_actor_module());
  EXPECT_EQ(Floats(average.actor().layer(0).weight())[0],
            static_cast<float>((Floats(old.actor().layer(0).weight())[0] +
                                static_cast<double>(Floats(newest.actor().layer(0).weight())[0])) /
                               2));
  const Checkpoint other = CheckpointOf(
      "num_processes: 6 anomaly_mean: 1 noise_std: 1.5 sampling_cost: 0.02 "
      "horizon: 300 messages: LAST_ACTION agent { } agent { }",
      old.actor(), 4);
  try {
    AverageCheckpoints({{"newest", newest}, {"other.ckpt", other}});
    FAIL() << "checkpoints of two scenarios were averaged";
  } catch (const WeightsError& e) {
    EXPECT_NE(std::string(e.what()).find("other.ckpt was trained on another scenario"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace marla
