// Writes the seed corpora of the fuzz targets (tests/fuzz/corpus/*): real messages of the
// default scenario. Run from the repository root: build/bin/make_fuzz_seeds tests/fuzz/corpus
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>

#include "env/config.h"
#include "policies/actor.h"
#include "policies/observation_model.h"
#include "rollout_worker/collector.h"
#include "wire/wire.h"

namespace {
void Write(const std::filesystem::path& path, const std::string& bytes) {
  std::filesystem::create_directories(path.parent_path());
  std::ofstream(path, std::ios::binary) << bytes;
}
}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: make_fuzz_seeds DIR\n");
    return 2;
  }
  const std::filesystem::path dir(argv[1]);
  marla::ExperimentConfig config = marla::ParseExperimentConfig("name: \"seed\" env { num_processes: 3 }", "seed");
  const marla::EnvSpec spec = marla::MakeEnvSpec(config.env());
  marla::ActorWeights weights;
  weights.set_observation_size(spec.observation_size());
  weights.set_num_actions(spec.num_actions());
  std::vector<float> w(static_cast<size_t>(spec.observation_size()) * spec.num_actions(), 0.1f),
      b(spec.num_actions(), 0.0f);
  *weights.add_layer() =
      marla::MakeDenseLayer(spec.observation_size(), spec.num_actions(), w.data(), b.data(), marla::DenseLayer::LINEAR);
  auto actor = std::make_shared<const marla::ActorNetwork>(marla::ActorNetwork::FromProto(weights));
  marla::RolloutCollector collector(marla::WithObservationModel(spec), 2, 1);
  marla::WorkerEnvelope batch;
  batch.set_session(7);
  *batch.mutable_trajectories() = marla::ToWire(collector.Collect(actor, 20), 1);
  Write(dir / "worker_envelope" / "batch.bin", marla::Serialize(batch));
  marla::WorkerEnvelope hello;
  hello.mutable_hello()->set_worker_name("seed");
  Write(dir / "worker_envelope" / "hello.bin", marla::Serialize(hello));
  marla::LearnerEnvelope assignment;
  assignment.mutable_assignment()->set_session(7);
  *assignment.mutable_assignment()->mutable_config() = config;
  *assignment.mutable_assignment()->mutable_weights() = weights;
  Write(dir / "learner_envelope" / "assignment.bin", marla::Serialize(assignment));
  marla::LearnerEnvelope grant;
  grant.mutable_grant()->set_min_steps(100);
  *grant.mutable_grant()->mutable_weights() = weights;
  Write(dir / "learner_envelope" / "grant.bin", marla::Serialize(grant));
  std::printf("wrote seeds under %s\n", dir.c_str());
  return 0;
}
