// The in-process trainer (cli/trainer.h): exact resume from a checkpoint, run configs,
// checkpoints `marla eval` reads, best.ckpt chosen on the validation episodes.
#include "cli/trainer.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <set>
#include <sstream>

#include "comparison/make_policy.h"
#include "env/config.h"
#include "learner/run_directory.h"
#include "learner/validation.h"
#include "process/checkpoint_file.h"
#include "tests/test_util.h"

namespace marla {
namespace {

namespace fs = std::filesystem;
using marla::testing::TempDir;

ExperimentConfig TinyConfig() {
  return ParseExperimentConfig(R"(
    seed: 4
    env { num_processes: 3 sampling_cost: 0.05 }
    ppo { batch_steps: 300 minibatch: 64 epochs: 2 rollout_envs: 8 }
    runtime { checkpoint_every: 1 }
  )",
                               "tiny");
}

TEST(TrainerTest, ResumeContinuesExactly) {
  const fs::path straight = TempDir("straight"), split = TempDir("split");
  // The split below ends its first part by a smaller budget, and the learning-rate decay
  // follows the budget (ScheduledLr: agent-steps and budget only), so the rate is held
  // constant here; a run resumed with the budget it started with decays exactly as one would.
  ExperimentConfig config = TinyConfig();
  config.mutable_ppo()->set_lr_decay_from(1.0);
  TrainOptions options;
  options.run_dir = straight.string();
  options.total_steps = 1500;
  const TrainReport whole = TrainInProcess(config, options);

  options.run_dir = split.string();
  options.total_steps = 700;
  TrainInProcess(config, options);
  options.resume = true;
  options.total_steps = 1500;
  const TrainReport resumed = TrainInProcess(config, options);

  EXPECT_EQ(whole.agent_steps, resumed.agent_steps);
  EXPECT_EQ(whole.updates, resumed.updates);
  const Checkpoint a = ReadCheckpoint(whole.final_checkpoint), b = ReadCheckpoint(resumed.final_checkpoint);
  EXPECT_EQ(a.next_episode(), b.next_episode());
  ASSERT_EQ(a.actor().layer_size(), b.actor().layer_size());
  for (int l = 0; l < a.actor().layer_size(); ++l) {
    EXPECT_EQ(a.actor().layer(l).weight(), b.actor().layer(l).weight()) << "layer " << l;
  }
  EXPECT_EQ(a.kl_coeff(), b.kl_coeff());
  // The resumed run's metrics continue the first part's rows: the same rows as the straight
  // run, but for the wall-clock column.
  auto rows = [](const fs::path& dir) {
    std::vector<std::string> out;
    for (auto cells : marla::testing::ReadCsvRows(dir / "metrics.csv", /*skip_header=*/false)) {
      if (cells.size() > 3) cells.erase(cells.begin() + 3);  // wall_seconds
      std::string joined;
      for (const auto& c : cells) joined += c + ",";
      out.push_back(joined);
    }
    return out;
  };
  const auto whole_rows = rows(straight), split_rows = rows(split);
  EXPECT_EQ(whole_rows.size(), whole.updates + 1);
  EXPECT_EQ(whole_rows, split_rows);
  EXPECT_TRUE(fs::exists(split / "config.textproto"));
  fs::remove_all(straight);
  fs::remove_all(split);
}

// Both training commands start from LoadRunConfig: a config file validated with its name in
// the error, or a run directory's latest checkpoint.
TEST(TrainerTest, LoadRunConfigReadsAConfigOrTheRunToResume) {
  EXPECT_THROW(LoadRunConfig("", "", ""), std::invalid_argument);
  const fs::path dir = TempDir("load-run-config");
  fs::create_directories(dir);
  const fs::path bad = dir / "bad.textproto", good = dir / "good.textproto";
  std::ofstream(bad) << "env { noise_std: -1 }\n";
  std::ofstream(good) << "name: \"tiny\" env { num_processes: 3 }\n";
  try {
    LoadRunConfig(bad.string(), "", "");
    ADD_FAILURE() << "a bad config was accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.textproto"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("noise_std"), std::string::npos) << e.what();
  }
  const RunConfig fresh = LoadRunConfig(good.string(), "", "");
  EXPECT_FALSE(fresh.resume);
  EXPECT_EQ(fresh.config.env().num_processes(), 3);
  EXPECT_EQ(fresh.run_dir.rfind("runs/tiny-", 0), 0u) << fresh.run_dir;
  EXPECT_EQ(LoadRunConfig(good.string(), "", "somewhere").run_dir, "somewhere");

  TrainOptions options;
  options.run_dir = (dir / "run").string();
  options.total_steps = 300;
  TrainInProcess(TinyConfig(), options);
  const RunConfig resumed = LoadRunConfig("", options.run_dir, "ignored");
  EXPECT_TRUE(resumed.resume);
  EXPECT_EQ(resumed.run_dir, options.run_dir);
  EXPECT_EQ(resumed.config.seed(), TinyConfig().seed());
  EXPECT_EQ(resumed.config.env().num_processes(), TinyConfig().env().num_processes());
  EXPECT_THROW(LoadRunConfig("", (dir / "nothing-here").string(), ""), CheckpointError);
  fs::remove_all(dir);
}

// A run trained before ppo.actor existed has an MLP in its checkpoints and no actor field in
// their config; resuming it under today's default (equivariant) must rebuild an MLP.
TEST(TrainerTest, ACheckpointFromBeforeTheActorFieldResumesAsAnMlp) {
  const fs::path dir = TempDir("old-run");
  ExperimentConfig config = TinyConfig();
  config.mutable_ppo()->set_actor(MLP);
  TrainOptions options;
  options.run_dir = dir.string();
  options.total_steps = 300;
  const TrainReport first = TrainInProcess(config, options);
  Checkpoint old = ReadCheckpoint(first.final_checkpoint);
  ASSERT_EQ(old.actor().kind(), ACTOR_KIND_UNSPECIFIED);  // an MLP message carries no kind
  old.mutable_config()->mutable_ppo()->clear_actor();
  WriteCheckpoint(first.final_checkpoint, old);
  fs::remove_all(dir / "checkpoints");

  const Checkpoint read = ReadLatestCheckpoint(dir.string());
  ASSERT_TRUE(read.config().ppo().has_actor());
  EXPECT_EQ(read.config().ppo().actor(), MLP);
  options.resume = true;
  options.total_steps = 600;
  const TrainReport resumed = TrainInProcess(read.config(), options);
  EXPECT_GT(resumed.agent_steps, first.agent_steps);
  EXPECT_FALSE(ReadCheckpoint(resumed.final_checkpoint).actor().has_kind());
  fs::remove_all(dir);
}

TEST(TrainerTest, CheckpointsAreReadableByEval) {
  const fs::path dir = TempDir("eval");
  TrainOptions options;
  options.run_dir = dir.string();
  options.total_steps = 300;
  TrainInProcess(TinyConfig(), options);
  const EnvSpec spec = MakeEnvSpec(TinyConfig().env());
  auto policy = MakePolicy("checkpoint:" + dir.string(), spec, 1);
  EvalOptions eval;
  eval.episodes = 200;
  EXPECT_EQ(Evaluate(spec, *policy, eval).episodes, 200);
  // A checkpoint for another scenario is refused with a reason, not a crash.
  EXPECT_THROW(MakePolicy("checkpoint:" + dir.string(),
                          MakeEnvSpec(ParseExperimentConfig("env { num_processes: 4 }", "t").env()), 1),
               PolicySpecError);
  EXPECT_THROW(MakePolicy("checkpoint:/nonexistent", spec, 1), PolicySpecError);
  const std::string garbage = (dir / "garbage.ckpt").string();
  WriteFileAtomically(garbage, "definitely not a checkpoint");
  EXPECT_THROW(MakePolicy("checkpoint:" + garbage, spec, 1), PolicySpecError);
  fs::remove_all(dir);
}

// The validation.csv rows of a run: update -> (Bayes risk, best flag).
std::map<uint64_t, std::pair<double, bool>> ValidationRows(const fs::path& dir) {
  std::map<uint64_t, std::pair<double, bool>> rows;
  for (const auto& cells : marla::testing::ReadCsvRows(dir / "validation.csv")) {
    EXPECT_EQ(cells.size(), 8u);
    if (cells.size() != 8) continue;
    EXPECT_EQ(rows.count(std::stoull(cells[0])), 0u) << "update " << cells[0] << " twice";
    rows[std::stoull(cells[0])] = {std::stod(cells[3]), cells[7] == "1"};
  }
  return rows;
}

// A resumed run keeps its best.ckpt bar only when it measures the way the checkpoint did.
TEST(TrainerTest, AResumedRunComparesBestRisksOnlyWhenMeasuredAlike) {
  Checkpoint checkpoint;
  checkpoint.set_best_bayes_risk(0.5);
  checkpoint.mutable_config()->set_seed(3);
  ExperimentConfig now;
  now.set_seed(3);
  EXPECT_EQ(ResumedBestRisk(checkpoint, now), 0.5);  // batch moving average both times
  now.mutable_runtime()->set_validation_episodes(100);
  EXPECT_EQ(ResumedBestRisk(checkpoint, now), std::numeric_limits<double>::infinity());  // validation newly on
  checkpoint.mutable_config()->mutable_runtime()->set_validation_episodes(100);
  EXPECT_EQ(ResumedBestRisk(checkpoint, now), 0.5);  // the same 100 episodes
  now.mutable_runtime()->set_validation_greedy(false);
  EXPECT_EQ(ResumedBestRisk(checkpoint, now), std::numeric_limits<double>::infinity());
  now.mutable_runtime()->set_validation_greedy(true);
  now.set_seed(4);  // other episodes
  EXPECT_EQ(ResumedBestRisk(checkpoint, now), std::numeric_limits<double>::infinity());
  checkpoint.clear_best_bayes_risk();
  now.set_seed(3);
  EXPECT_EQ(ResumedBestRisk(checkpoint, now), std::numeric_limits<double>::infinity());
}

// With runtime.validation_episodes, best.ckpt is the periodic checkpoint that did best on the
// validation episodes: replaying every kept checkpoint on them finds none better.
TEST(TrainerTest, BestCheckpointIsTheOneThatDidBestOnTheValidationEpisodes) {
  const fs::path dir = TempDir("validation");
  ExperimentConfig config = TinyConfig();
  config.mutable_runtime()->set_validation_episodes(400);
  // Sampled actions, so every change of the weights shows in the validation risk (a greedy
  // policy can stay the same action for action over a few small updates).
  config.mutable_runtime()->set_validation_greedy(false);
  config.mutable_runtime()->set_keep_checkpoints(100);
  config.mutable_ppo()->set_lr(0.01);  // big steps, so the checkpoints differ
  TrainOptions options;
  options.run_dir = dir.string();
  options.total_steps = 3000;
  const TrainReport report = TrainInProcess(config, options);

  const auto rows = ValidationRows(dir);
  ASSERT_EQ(rows.size(), report.updates);  // checkpoint_every: 1
  const Checkpoint best = ReadCheckpoint((dir / "best.ckpt").string());
  const EnvSpec spec = MakeEnvSpec(config.env());
  const Validator validator(spec, ValidatedRuntimeConfig(config.runtime()), config.seed());
  const double best_risk = validator.Run(best.actor()).bayes_risk.mean;
  EXPECT_DOUBLE_EQ(best_risk, best.best_bayes_risk());  // replaying gives what was recorded
  double running_min = std::numeric_limits<double>::infinity(), lowest_replayed = running_min;
  std::set<double> distinct;
  for (const auto& [update, row] : rows) {
    EXPECT_EQ(row.second, row.first < running_min) << "best flag of update " << update;
    running_min = std::min(running_min, row.first);
    char name[64];
    std::snprintf(name, sizeof name, "ckpt-%08llu.ckpt", static_cast<unsigned long long>(update));
    const Checkpoint periodic = ReadCheckpoint((dir / "checkpoints" / name).string());
    const double replayed = validator.Run(periodic.actor()).bayes_risk.mean;
    EXPECT_NEAR(replayed, row.first, 1e-5 * (1 + row.first)) << "update " << update;  // csv keeps 6 digits
    lowest_replayed = std::min(lowest_replayed, replayed);
    distinct.insert(replayed);
  }
  EXPECT_DOUBLE_EQ(best_risk, lowest_replayed);
  EXPECT_NEAR(best_risk, running_min, 1e-5 * (1 + running_min));
  EXPECT_GT(distinct.size(), 2u);  // the selection had a choice to make
  // The validation episodes are none of those `marla eval` and the final comparison use.
  EXPECT_NE(validator.seed(), config.seed());
  EXPECT_NE(validator.seed(), config.seed() + 1000);

  // Resuming after update 4 drops the later rows (trained again) and continues them.
  const uint64_t updates = report.updates;
  fs::remove_all(dir / "final.ckpt");
  for (const auto& entry : fs::directory_iterator(dir / "checkpoints")) {
    if (entry.path().filename().string() > "ckpt-00000004.ckpt") fs::remove(entry.path());
  }
  options.resume = true;
  TrainInProcess(config, options);
  const auto resumed_rows = ValidationRows(dir);
  EXPECT_EQ(resumed_rows.size(), updates);
  for (const auto& [update, row] : rows) {
    ASSERT_EQ(resumed_rows.count(update), 1u) << update;
    EXPECT_EQ(resumed_rows.at(update), row) << "update " << update;
  }
  fs::remove_all(dir);
}

// With runtime.validation_paired, a checkpoint becomes best.ckpt only when it beats best.ckpt
// on the validation episodes by a paired 95% interval: replaying the kept checkpoints gives
// every row's flag, and the rule keeps a checkpoint whose mean alone was lower.
TEST(TrainerTest, PairedSelectionMovesBestOnlyOnAPairedWin) {
  const fs::path dir = TempDir("paired");
  ExperimentConfig config = TinyConfig();
  config.mutable_runtime()->set_validation_episodes(400);
  config.mutable_runtime()->set_validation_greedy(false);
  config.mutable_runtime()->set_validation_paired(true);
  config.mutable_runtime()->set_keep_checkpoints(100);
  config.mutable_ppo()->set_lr(0.01);
  TrainOptions options;
  options.run_dir = dir.string();
  options.total_steps = 20000;
  const TrainReport report = TrainInProcess(config, options);

  const auto rows = ValidationRows(dir);
  ASSERT_EQ(rows.size(), report.updates);
  const EnvSpec spec = MakeEnvSpec(config.env());
  const Validator validator(spec, ValidatedRuntimeConfig(config.runtime()), config.seed());
  std::optional<EvalSummary> best;
  uint64_t best_update = 0;
  int kept_on_a_lower_mean = 0, moves = 0;
  for (const auto& [update, row] : rows) {
    char name[64];
    std::snprintf(name, sizeof name, "ckpt-%08llu.ckpt", static_cast<unsigned long long>(update));
    const EvalSummary replayed = validator.Run(ReadCheckpoint((dir / "checkpoints" / name).string()).actor());
    bool beats = true;
    if (best) {
      const MeanCi d = PairedDifference(replayed, *best);
      beats = d.mean + d.ci95 < 0.0;
      if (!beats && replayed.bayes_risk.mean < best->bayes_risk.mean) ++kept_on_a_lower_mean;
    }
    EXPECT_EQ(row.second, beats) << "best flag of update " << update;
    if (beats) {
      best = replayed;
      best_update = update;
      ++moves;
    }
  }
  const Checkpoint best_file = ReadCheckpoint((dir / "best.ckpt").string());
  EXPECT_EQ(best_file.updates(), best_update);
  EXPECT_DOUBLE_EQ(best_file.best_bayes_risk(), best->bayes_risk.mean);
  EXPECT_GE(moves, 2);                 // training improved on the first checkpoint measurably
  EXPECT_GE(kept_on_a_lower_mean, 1);  // and the plain rule would have moved where this did not
  fs::remove_all(dir);
}

// A paired run resumed from its checkpoint plays best.ckpt's validation episodes again and
// makes the choices the run would have made straight through.
TEST(TrainerTest, PairedSelectionResumesAsItWouldHaveGoneOn) {
  const fs::path straight = TempDir("paired-straight"), split = TempDir("paired-split");
  ExperimentConfig config = TinyConfig();
  config.mutable_runtime()->set_validation_episodes(400);
  config.mutable_runtime()->set_validation_greedy(false);
  config.mutable_runtime()->set_validation_paired(true);
  config.mutable_ppo()->set_lr(0.01);
  config.mutable_ppo()->set_lr_decay_from(1.0);  // a constant rate: the split's budgets differ
  TrainOptions options;
  options.run_dir = straight.string();
  options.total_steps = 20000;
  TrainInProcess(config, options);
  options.run_dir = split.string();
  options.total_steps = 8000;
  const uint64_t split_after = TrainInProcess(config, options).updates;
  options.resume = true;
  options.total_steps = 20000;
  TrainInProcess(config, options);

  const auto whole = ValidationRows(straight), resumed = ValidationRows(split);
  EXPECT_EQ(resumed, whole);
  // After the split, some checkpoint had a lower mean than best.ckpt and was not taken: the
  // comparison the resumed run made was the paired one, on best.ckpt's replayed episodes.
  double bar = std::numeric_limits<double>::infinity();
  int kept_after_split = 0;
  for (const auto& [update, row] : whole) {
    if (update > split_after && !row.second && row.first < bar) ++kept_after_split;
    if (row.second) bar = row.first;
  }
  EXPECT_GE(kept_after_split, 1);
  EXPECT_EQ(ReadCheckpoint((split / "best.ckpt").string()).updates(),
            ReadCheckpoint((straight / "best.ckpt").string()).updates());
  fs::remove_all(straight);
  fs::remove_all(split);
}

}  // namespace
}  // namespace marla
