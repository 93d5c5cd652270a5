// TrainingDriver: one update's bookkeeping, and the failure policy both drivers share (a
// periodic checkpoint that cannot be written is counted and training goes on).
#include "learner/training_driver.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "env/config.h"
#include "policies/actor.h"
#include "policies/observation_model.h"
#include "process/checkpoint_file.h"
#include "rollout_worker/collector.h"
#include "tests/test_util.h"

namespace marla {
namespace {

namespace fs = std::filesystem;
using marla::testing::TempDir;

ExperimentConfig TinyConfig() {
  return ParseExperimentConfig(R"(
    seed: 4
    env { num_processes: 3 sampling_cost: 0.05 }
    ppo { batch_steps: 300 minibatch: 64 epochs: 1 rollout_envs: 8 total_agent_steps: 100000 }
    runtime { checkpoint_every: 1 }
  )",
                               "tiny");
}

TrajectoryBatch Collect(RolloutCollector& collector, const TrainingDriver& driver) {
  auto actor = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(driver.ExportActor()));
  return collector.Collect(actor, driver.ppo().batch_steps());
}

std::vector<std::string> Lines(const fs::path& path) {
  std::ifstream in(path);
  std::vector<std::string> lines;
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

TEST(TrainingDriverTest, AnUpdateWritesItsRowAndCheckpointAndAdvancesThePolicy) {
  const fs::path dir = TempDir("driver-row");
  TrainingDriver driver(TinyConfig(),
                        {dir.string(), false, std::nullopt, "trainer", [](LogLevel, const std::string&) {}, {}});
  RolloutCollector collector(WithObservationModel(driver.spec()), driver.ppo().rollout_envs(), 11);
  const TrajectoryBatch batch = Collect(collector, driver);
  BatchOrigin origin;
  origin.workers = 3;
  origin.policy_lag_max = 2;
  origin.next_episode = static_cast<uint64_t>(collector.next_episode());
  const uint64_t version = driver.policy_version();
  ASSERT_TRUE(driver.Train(batch, origin));
  EXPECT_EQ(driver.updates(), 1u);
  EXPECT_EQ(driver.agent_steps(), static_cast<uint64_t>(batch.steps()));
  EXPECT_GT(driver.policy_version(), version);
  const auto rows = Lines(dir / "metrics.csv");
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[1].substr(0, 2), "1,");
  EXPECT_EQ(rows[1].substr(rows[1].size() - 4), ",2,3") << "policy_lag_max and workers come from the origin";
  const Checkpoint checkpoint = ReadCheckpoint((dir / "checkpoints" / "ckpt-00000001.ckpt").string());
  EXPECT_EQ(checkpoint.updates(), 1u);
  EXPECT_EQ(checkpoint.next_episode(), *origin.next_episode);
  // What the actor observed travels with it: the scenario's increments, when it has peer evidence.
  EXPECT_EQ(checkpoint.observation_model().SerializeAsString(), ObservationModelOf(driver.spec()).SerializeAsString());
  EXPECT_EQ(checkpoint.observation_model().peer_evidence_stay_size(), driver.spec().has_peer_evidence() ? 24 : 0);
  EXPECT_EQ(driver.counters().checkpoint_failures, 0u);
  fs::remove_all(dir);
}

TEST(TrainingDriverTest, ACheckpointThatCannotBeWrittenIsCountedAndTrainingGoesOn) {
  const fs::path dir = TempDir("driver-full-disk");
  std::vector<std::string> errors;
  TrainingDriver driver(TinyConfig(), {dir.string(),
                                       false,
                                       std::nullopt,
                                       "trainer",
                                       [&](LogLevel level, const std::string& message) {
                                         if (level == LogLevel::kError) errors.push_back(message);
                                       },
                                       {}});
  // checkpoints/ becomes a file: every periodic checkpoint write fails, as on a full disk.
  fs::remove_all(dir / "checkpoints");
  std::ofstream(dir / "checkpoints") << "in the way";
  RolloutCollector collector(WithObservationModel(driver.spec()), driver.ppo().rollout_envs(), 11);
  ASSERT_TRUE(driver.Train(Collect(collector, driver), {}));
  ASSERT_TRUE(driver.Train(Collect(collector, driver), {}));
  EXPECT_EQ(driver.updates(), 2u);
  EXPECT_EQ(driver.counters().checkpoint_failures, 2u);
  EXPECT_EQ(errors.size(), 2u);
  EXPECT_EQ(Lines(dir / "metrics.csv").size(), 3u) << "the metrics rows are still written";
  EXPECT_TRUE(fs::exists(dir / "best.ckpt")) << "best.ckpt is written before the periodic checkpoint";
  EXPECT_EQ(ReadCheckpoint(driver.SaveFinal(std::nullopt)).updates(), 2u);
  fs::remove_all(dir);
}

TEST(TrainingDriverTest, TheConfigIsValidatedWithItsSourceAndTheStepBudget) {
  const TrainingConfig validated = ValidateTrainingConfig(TinyConfig(), "tiny.textproto", 1234);
  EXPECT_EQ(validated.config.ppo().total_agent_steps(), 1234u);
  EXPECT_EQ(validated.spec.num_processes, 3);
  ExperimentConfig bad = TinyConfig();
  bad.mutable_ppo()->set_batch_steps(-1);
  try {
    ValidateTrainingConfig(bad, "tiny.textproto");
    FAIL() << "a negative batch_steps was accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("tiny.textproto"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace marla
