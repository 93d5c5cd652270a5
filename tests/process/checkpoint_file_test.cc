#include "process/checkpoint_file.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "env/config.h"
#include "tests/random_actor.h"
#include "tests/test_util.h"

namespace marla {
namespace {

Checkpoint SmallCheckpoint() {
  const std::string text = "seed: 3 env { num_processes: 4 agent { } agent { } }";
  Checkpoint checkpoint;
  *checkpoint.mutable_config() = ParseExperimentConfig(text, "<test>");
  const EnvSpec spec = MakeEnvSpec(checkpoint.config().env(), "<test>");
  *checkpoint.mutable_actor() = testing::RandomLinearActor(spec, /*seed=*/5, /*scale=*/1.0, /*stop_bias=*/0.0f);
  checkpoint.set_updates(42);
  return checkpoint;
}

std::string ReadBytes(const std::string& path) { return testing::ReadTextFile(path); }
void WriteBytes(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary | std::ios::trunc) << bytes;
}

// Every single flipped bit of a written checkpoint is refused (CRC-32 catches them all), where
// without a checksum some flips parse and silently change the weights.
TEST(CheckpointFileTest, EveryFlippedBitIsRefusedAndAnIntactFileReadsBack) {
  const auto dir = testing::TempDir("checkpoint-crc", true);
  const std::string path = (dir / "a.ckpt").string(), damaged = (dir / "b.ckpt").string();
  const Checkpoint written = SmallCheckpoint();
  WriteCheckpoint(path, written);
  const Checkpoint read = ReadCheckpoint(path);
  EXPECT_EQ(read.format_version(), 2);
  EXPECT_EQ(read.updates(), 42u);
  EXPECT_EQ(read.actor().SerializeAsString(), written.actor().SerializeAsString());
  const std::string bytes = ReadBytes(path);
  int accepted = 0;
  for (size_t bit = 0; bit < 8 * bytes.size(); ++bit) {
    std::string flipped = bytes;
    flipped[bit / 8] = static_cast<char>(flipped[bit / 8] ^ (1 << (bit % 8)));
    WriteBytes(damaged, flipped);
    try {
      ReadCheckpoint(damaged);
      ++accepted;
      ADD_FAILURE() << "a checkpoint with bit " << bit << " flipped was read";
    } catch (const CheckpointError&) {
    }
    if (accepted > 3) break;
  }
  std::filesystem::remove_all(dir);
}

// A checkpoint written before checksums (format 1, no trailing field) still loads.
TEST(CheckpointFileTest, AFormatOneCheckpointWithoutChecksumStillLoads) {
  const auto dir = testing::TempDir("checkpoint-v1", true);
  const std::string path = (dir / "old.ckpt").string();
  Checkpoint old = SmallCheckpoint();
  old.set_format_version(1);
  WriteBytes(path, old.SerializeAsString());
  EXPECT_EQ(ReadCheckpoint(path).updates(), 42u);
  // A format-2 file whose checksum field was cut off is not taken for a format-1 one.
  Checkpoint no_sum = SmallCheckpoint();
  no_sum.set_format_version(2);
  WriteBytes(path, no_sum.SerializeAsString());
  EXPECT_THROW(ReadCheckpoint(path), CheckpointError);
  std::filesystem::remove_all(dir);
}

// A run directory's periodic checkpoints are the ckpt-*.ckpt files of checkpoints/, oldest
// first; a run directory resolves to final.ckpt, else to the newest of them.
TEST(CheckpointFileTest, ARunDirectoryListsItsPeriodicCheckpointsOldestFirst) {
  const auto dir = testing::TempDir("checkpoint-list", true);
  EXPECT_TRUE(PeriodicCheckpointFiles(dir.string()).empty());  // no checkpoints/ at all
  EXPECT_THROW(ResolveCheckpointPath(dir.string()), CheckpointError);
  std::filesystem::create_directories(dir / "checkpoints");
  for (const char* name : {"ckpt-00000020.ckpt", "ckpt-00000003.ckpt", "other.ckpt", "ckpt-00000007.tmp"}) {
    WriteCheckpoint((dir / "checkpoints" / name).string(), SmallCheckpoint());
  }
  const std::vector<std::string> files = PeriodicCheckpointFiles(dir.string());
  ASSERT_EQ(files.size(), 2u);
  EXPECT_EQ(std::filesystem::path(files[0]).filename(), "ckpt-00000003.ckpt");
  EXPECT_EQ(std::filesystem::path(files[1]).filename(), "ckpt-00000020.ckpt");
  EXPECT_EQ(ResolveCheckpointPath(dir.string()), files[1]);
  WriteCheckpoint((dir / "final.ckpt").string(), SmallCheckpoint());
  EXPECT_EQ(ResolveCheckpointPath(dir.string()), (dir / "final.ckpt").string());
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace marla
