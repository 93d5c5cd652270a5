// Checkpoint files: written atomically (temp file, fsync, rename, fsync of the directory), so a
// crash leaves the old file or the new one, never half of one; read with size limits, so a
// truncated or foreign file is an error, not a crash.
#ifndef MARLA_PROCESS_CHECKPOINT_FILE_H_
#define MARLA_PROCESS_CHECKPOINT_FILE_H_

#include <stdexcept>
#include <string>
#include <vector>

#include "marla/policy.pb.h"

namespace marla {

class CheckpointError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

inline constexpr size_t kMaxCheckpointBytes = size_t{1} << 30;

// Writes `bytes` to `path` atomically; throws CheckpointError naming the path and errno text.
void WriteFileAtomically(const std::string& path, const std::string& bytes);
void WriteCheckpoint(const std::string& path, const Checkpoint& checkpoint);
// Checks the format; a config without ppo.actor (an older checkpoint) gets the kind of the
// actor the file holds.
Checkpoint ReadCheckpoint(const std::string& path);
// A run directory's periodic checkpoints, checkpoints/ckpt-NNNNNNNN.ckpt, oldest first (their
// names hold the update count, zero-padded). Empty when there are none or no such directory.
std::vector<std::string> PeriodicCheckpointFiles(const std::string& run_dir);
// A checkpoint file itself, or in a run directory its final checkpoint (final.ckpt), else its
// newest periodic one (checkpoints/ckpt-*.ckpt). Throws CheckpointError if there is none.
std::string ResolveCheckpointPath(const std::string& path);
// For resuming: of final.ckpt and checkpoints/ckpt-*.ckpt, the readable one with the most
// updates (a crash may leave a final.ckpt older than the periodic ones). Unreadable files are
// skipped and described in `skipped`. Throws CheckpointError if none is readable.
Checkpoint ReadLatestCheckpoint(const std::string& run_dir, std::string* path = nullptr,
                                std::string* skipped = nullptr);

}  // namespace marla

#endif  // MARLA_PROCESS_CHECKPOINT_FILE_H_
