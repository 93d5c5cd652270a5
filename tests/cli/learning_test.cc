// Learning tests: train a team from scratch in process and compare it with the classical rules
// on held-out episodes (minutes each; label `learning`).
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "cli/trainer.h"
#include "comparison/make_policy.h"
#include "env/config.h"
#include "evaluation/eval_stats.h"
#include "tests/test_util.h"

namespace marla {
namespace {

namespace fs = std::filesystem;
using marla::testing::TempDir;

// The classical team a learned one must beat: `kind` at the best of `ps`, on `episodes`
// held-out episodes (seed 77), the learned team sampling its actions unless `greedy`.
struct Rival {
  std::string kind;
  std::vector<double> ps;
  int episodes = 20000;
  bool greedy = false;
};

// Trains `config_text` from scratch in process for `steps` agent-steps (0: the config's own
// budget), then evaluates the final policy and every `rival.kind`:P team on the same held-out
// episodes, and expects the learned team's Bayes risk minus the best of them, paired episode by
// episode, to have its upper 95% bound below zero. `threshold` teams play without messages (the
// bar for any team that talks), the other kinds with them.
void ExpectLearnedTeamBeats(const std::string& config_text, uint64_t steps, const Rival& rival) {
  const ExperimentConfig config = ParseExperimentConfig(config_text, "learning");
  const fs::path dir = TempDir("learning");
  TrainOptions options;
  options.run_dir = dir.string();
  if (steps > 0) options.total_steps = steps;
  const TrainReport report = TrainInProcess(config, options);

  const EnvSpec spec = MakeEnvSpec(config.env());
  EnvSpec baseline_spec = spec;
  if (rival.kind == "threshold") baseline_spec.messages = NONE;
  EvalOptions eval;
  eval.episodes = rival.episodes;
  eval.seed = 77;
  auto learned = MakePolicy("checkpoint:" + report.final_checkpoint, spec, 77, rival.greedy);
  const EvalSummary marla = Evaluate(spec, *learned, eval);
  std::optional<EvalSummary> best;
  for (double p : rival.ps) {
    auto baseline = MakePolicy(rival.kind + ":" + std::to_string(p), baseline_spec, 77);
    EvalSummary s = Evaluate(baseline_spec, *baseline, eval);
    if (!best || s.bayes_risk.mean < best->bayes_risk.mean) best = std::move(s);
  }
  const MeanCi d = PairedDifference(marla, *best);
  std::printf(
      "MARLA%s %.4f ± %.4f after %llu agent-steps in %.0f s; best %s %.4f ± %.4f (%s) on %d episodes; "
      "paired %+.4f ± %.4f\n",
      rival.greedy ? " (greedy)" : "", marla.bayes_risk.mean, marla.bayes_risk.ci95,
      static_cast<unsigned long long>(report.agent_steps), report.wall_seconds, rival.kind.c_str(),
      best->bayes_risk.mean, best->bayes_risk.ci95, best->policy.c_str(), rival.episodes, d.mean, d.ci95);
  EXPECT_LT(d.mean + d.ci95, 0.0);
  fs::remove_all(dir);
}

std::string ReadSourceFile(const std::string& relative) {
  std::ifstream in(std::string(MARLA_SOURCE_DIR) + "/" + relative);
  std::ostringstream text;
  text << in.rdbuf();
  if (!in) ADD_FAILURE() << "cannot read " << relative;
  return text.str();
}

// M = 5, K = 2 independent, LAST_ACTION, c = 0.01, LEARNED declarations, every PPO default:
// the learned team must beat the best fusion team on the same channel, i.e. it must have
// learned more from the messages than a peer's declaration.
TEST(LearningTest, LearnedTeamBeatsTheBestFusionTeam) {
  ExpectLearnedTeamBeats(R"(
    seed: 1
    env { num_processes: 5 sampling_cost: 0.01 messages: LAST_ACTION declaration: LEARNED }
  )",
                         MARLA_LEARNING_TEST_STEPS, {"fusion", {0.8, 0.85, 0.9, 0.93, 0.95}});
}

TEST(LearningTest, AnEnvOnlyConfigLearnsTheDefaultScenario) {
  // `env { }`: M = 10, K = 2 independent, LAST_ACTION, c = 0.01, ARGMAX_POSTERIOR declarations,
  // and every PPO default, against the best threshold team without messages.
  ExpectLearnedTeamBeats("env { }", MARLA_DEFAULT_SCENARIO_TEST_STEPS, {"threshold", {0.7, 0.8, 0.9, 0.95}});
}

// The README's main command's config (M = 10, the echo-aware recipe, 18M agent-steps), trained
// in process: the learned team, greedy, must beat the best aif team on 100,000 held-out
// episodes, so the test fails if the team falls back to aif's level. (It reads aif-echo's
// evidence and ends level with aif-echo, which it is not asked to beat: docs/learning.md.)
TEST(LearningTest, TheReadmeConfigBeatsTheBestAifTeam) {
  ExpectLearnedTeamBeats(ReadSourceFile("deploy/configs/independent-echo.textproto"), 0,
                         {"aif", {0.94, 0.95, 0.96}, 100000, /*greedy=*/true});
}

}  // namespace
}  // namespace marla
