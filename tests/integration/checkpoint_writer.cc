// Test helper for CheckpointKillTest: writes checkpoints into a run directory as fast as it can
// (RunDirectory::SavePeriodic, the learner's own path), each with a 512 KB payload derived from
// its update number, until it is killed. Usage: checkpoint_writer RUN_DIR
#include <cstdio>
#include <string>

#include "learner/run_directory.h"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: checkpoint_writer RUN_DIR\n");
    return 2;
  }
  marla::ExperimentConfig config;
  config.set_name("checkpoint-kill");
  marla::RunDirectory run_dir(argv[1], /*resume=*/false, config);
  for (uint64_t update = 1;; ++update) {
    marla::Checkpoint checkpoint;
    *checkpoint.mutable_config() = config;
    checkpoint.mutable_actor()->set_policy_version(update);
    checkpoint.set_updates(update);
    checkpoint.set_agent_steps(update * 1000);
    std::string payload(size_t{512} << 10, '\0');
    for (size_t i = 0; i < payload.size(); ++i) payload[i] = static_cast<char>((update * 131 + i) & 0xff);
    checkpoint.set_optimizer(payload);
    run_dir.SavePeriodic(checkpoint, /*keep=*/2);
  }
}
