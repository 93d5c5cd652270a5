#include "cli/average_command.h"

#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>

#include "env/config.h"
#include "process/checkpoint_file.h"
#include "tests/random_actor.h"
#include "tests/test_util.h"

namespace marla {
namespace {

constexpr const char* kEnv =
    "num_processes: 5 anomaly_mean: 1 noise_std: 1.5 sampling_cost: 0.01 horizon: 300 messages: LAST_ACTION "
    "agent { } agent { }";

float FirstWeight(const Checkpoint& checkpoint) {
  float value;
  std::memcpy(&value, checkpoint.actor().layer(0).weight().data(), sizeof value);
  return value;
}

// A run directory as training leaves it: final.ckpt and periodic checkpoints, one of them
// holding the same update count as final.ckpt.
TEST(AverageCommandTest, TheLastCheckpointsOfARunDirectoryAreAveragedOnce) {
  const std::filesystem::path dir = testing::TempDir("average-run", /*create=*/true);
  std::filesystem::create_directories(dir / "checkpoints");
  const EnvSpec spec = testing::SpecFromText(kEnv);
  std::vector<Checkpoint> written;
  for (uint64_t updates : {10, 20, 30}) {
    Checkpoint checkpoint;
    *checkpoint.mutable_config() = ParseExperimentConfig(std::string("env { ") + kEnv + " }", "<test>");
    *checkpoint.mutable_actor() = testing::RandomLinearActor(spec, updates, 3.0, -2.0f);
    checkpoint.set_updates(updates);
    WriteCheckpoint((dir / "checkpoints" / ("ckpt-000000" + std::to_string(updates) + ".ckpt")).string(), checkpoint);
    if (updates == 30) WriteCheckpoint((dir / "final.ckpt").string(), checkpoint);
    written.push_back(checkpoint);
  }
  AverageCommandOptions options;
  options.inputs = {dir.string()};
  options.out_path = (dir / "average.ckpt").string();
  options.last = 2;
  ASSERT_EQ(RunAverageCommand(options), 0);
  const Checkpoint average = ReadCheckpoint(options.out_path);
  EXPECT_EQ(average.updates(), 30u);
  EXPECT_FLOAT_EQ(FirstWeight(average), (FirstWeight(written[1]) + FirstWeight(written[2])) / 2);
  options.last = 0;
  ASSERT_EQ(RunAverageCommand(options), 0);
  EXPECT_FLOAT_EQ(
      FirstWeight(ReadCheckpoint(options.out_path)),
      static_cast<float>(
          (static_cast<double>(FirstWeight(written[0])) + FirstWeight(written[1]) + FirstWeight(written[2])) / 3));
  options.inputs = {(dir / "empty").string()};
  std::filesystem::create_directories(dir / "empty");
  EXPECT_THROW(RunAverageCommand(options), CheckpointError);
}

}  // namespace
}  // namespace marla
