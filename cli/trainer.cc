#include "cli/trainer.h"

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <vector>

#include "common/actor.h"
#include "common/checkpoint_file.h"
#include "common/config.h"
#include "common/rng.h"
#include "learner/ppo_learner.h"
#include "rollout_worker/collector.h"

namespace marla {
namespace fs = std::filesystem;

namespace {

constexpr uint64_t kRolloutStream = 0x2011;

std::string CheckpointName(uint64_t updates) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "ckpt-%08llu.ckpt", static_cast<unsigned long long>(updates));
  return buf;
}

void PruneCheckpoints(const fs::path& dir, int keep) {
  std::vector<fs::path> files;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const auto name = entry.path().filename().string();
    if (name.rfind("ckpt-", 0) == 0 && entry.path().extension() == ".ckpt") files.push_back(entry.path());
  }
  std::sort(files.begin(), files.end());
  for (size_t i = 0; i + keep < files.size(); ++i) fs::remove(files[i], ec);
}

}  // namespace

TrainReport TrainInProcess(const ExperimentConfig& config_in, const TrainOptions& options) {
  ExperimentConfig config = config_in;
  const EnvSpec spec = MakeEnvSpec(config.env(), "config");
  *config.mutable_ppo() = ValidatedPpoConfig(config.ppo(), "config");
  const PpoConfig& ppo = config.ppo();
  const uint64_t total = options.total_steps.value_or(ppo.total_agent_steps());

  const fs::path run_dir(options.run_dir);
  const fs::path ckpt_dir = run_dir / "checkpoints";
  std::error_code ec;
  fs::create_directories(ckpt_dir, ec);
  if (ec) throw CheckpointError("cannot create run directory " + ckpt_dir.string() + ": " + ec.message());

  PpoLearner learner(spec, ppo, config.seed());
  TrainReport report;
  uint64_t next_episode = 0;
  double wall_offset = 0;
  if (options.resume) {
    const Checkpoint checkpoint = ReadCheckpoint(ResolveCheckpointPath(run_dir.string()));
    learner.LoadState(checkpoint);
    report.agent_steps = checkpoint.agent_steps();
    report.episodes = checkpoint.episodes();
    report.updates = checkpoint.updates();
    next_episode = checkpoint.next_episode();
    wall_offset = checkpoint.wall_seconds();
  } else {
    WriteFileAtomically((run_dir / "config.textproto").string(), ConfigToText(config));
  }

  const fs::path metrics_path = run_dir / "metrics.csv";
  const bool new_metrics = !options.resume || !fs::exists(metrics_path);
  std::ofstream metrics(metrics_path, new_metrics ? std::ios::trunc : std::ios::app);
  if (!metrics) throw CheckpointError("cannot write " + metrics_path.string());
  if (new_metrics) {
    metrics << "update,agent_steps,episodes,wall_seconds,bayes_risk,error_rate,avg_samples,policy_loss,value_loss,"
               "kl,kl_coeff,entropy,lr,explained_variance,clip_fraction,policy_lag,workers\n";
  }

  RolloutCollector collector(spec, ppo.rollout_envs(), DeriveSeed(config.seed(), kRolloutStream),
                             static_cast<int64_t>(next_episode));
  const auto start = std::chrono::steady_clock::now();
  auto wall = [&] { return wall_offset + std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(); };

  auto save = [&](const fs::path& path) {
    Checkpoint checkpoint;
    *checkpoint.mutable_config() = config;
    learner.SaveState(checkpoint);
    checkpoint.set_agent_steps(report.agent_steps);
    checkpoint.set_episodes(report.episodes);
    checkpoint.set_updates(report.updates);
    checkpoint.set_next_episode(static_cast<uint64_t>(collector.next_episode()));
    checkpoint.set_wall_seconds(wall());
    WriteCheckpoint(path.string(), checkpoint);
  };

  double risk_avg = 0, error_avg = 0;
  bool have_avg = false;
  const uint64_t steps_at_start = report.agent_steps;
  while (report.agent_steps < total) {
    if (options.stop && options.stop->load()) {
      report.stopped_early = true;
      break;
    }
    auto actor = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(learner.ExportActor()));
    const TrajectoryBatch batch = collector.Collect(actor, ppo.batch_steps());
    const UpdateStats stats = learner.Update(batch, report.agent_steps);
    report.agent_steps += static_cast<uint64_t>(batch.steps());
    report.episodes += static_cast<uint64_t>(batch.episodes);
    ++report.updates;
    const double risk = batch.bayes_risk_sum / batch.episodes;
    const double error = batch.wrong_sum / (static_cast<double>(batch.episodes) * spec.num_agents);
    const double ass = batch.samples_sum / (static_cast<double>(batch.episodes) * spec.num_agents);
    risk_avg = have_avg ? 0.8 * risk_avg + 0.2 * risk : risk;
    error_avg = have_avg ? 0.8 * error_avg + 0.2 * error : error;
    have_avg = true;
    const double secs = wall();
    metrics << report.updates << ',' << report.agent_steps << ',' << report.episodes << ',' << secs << ',' << risk << ','
            << error << ',' << ass << ',' << stats.policy_loss << ',' << stats.value_loss << ',' << stats.kl << ','
            << stats.kl_coeff << ',' << stats.entropy << ',' << stats.lr << ',' << stats.explained_variance << ','
            << stats.clip_fraction << ",0,1\n";
    metrics.flush();
    if (report.updates % static_cast<uint64_t>(options.checkpoint_every) == 0) {
      save(ckpt_dir / CheckpointName(report.updates));
      PruneCheckpoints(ckpt_dir, options.keep_checkpoints);
    }
    if (options.on_update) {
      const double run_secs = secs - wall_offset;
      options.on_update({report.agent_steps, total, report.episodes, report.updates, learner.policy_version(), secs,
                         run_secs > 0 ? (report.agent_steps - steps_at_start) / run_secs : 0.0, risk_avg, error_avg});
    }
  }
  report.wall_seconds = wall();
  report.final_bayes_risk_avg = risk_avg;
  report.final_checkpoint = (run_dir / "final.ckpt").string();
  save(report.final_checkpoint);
  return report;
}

}  // namespace marla
