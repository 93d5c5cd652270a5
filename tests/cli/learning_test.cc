// Learning tests: train a team from scratch in process and compare it with the classical rules
// on held-out episodes (minutes each; label `learning`).
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <initializer_list>
#include <optional>
#include <string>

#include "cli/trainer.h"
#include "comparison/make_policy.h"
#include "env/config.h"
#include "evaluation/eval_stats.h"
#include "tests/test_util.h"

namespace marla {
namespace {

namespace fs = std::filesystem;
using marla::testing::TempDir;

// Trains `config_text` from scratch in process for `steps` agent-steps, then evaluates the
// final policy (sampling its actions) and every `kind`:P team on the same 20,000 held-out
// episodes (seed 77), and expects the learned team's Bayes risk minus the best of them,
// paired episode by episode, to have its upper 95% bound below zero. `threshold` teams play
// without messages (the bar for any team that talks), `fusion` with them.
void ExpectLearnedTeamBeats(const std::string& config_text, uint64_t steps, const std::string& kind,
                            std::initializer_list<double> ps) {
  const ExperimentConfig config = ParseExperimentConfig(config_text, "learning");
  const fs::path dir = TempDir("learning");
  TrainOptions options;
  options.run_dir = dir.string();
  options.total_steps = steps;
  const TrainReport report = TrainInProcess(config, options);

  const EnvSpec spec = MakeEnvSpec(config.env());
  EnvSpec baseline_spec = spec;
  if (kind == "threshold") baseline_spec.messages = NONE;
  EvalOptions eval;
  eval.episodes = 20000;
  eval.seed = 77;
  auto learned = MakePolicy("checkpoint:" + report.final_checkpoint, spec, 77);
  const EvalSummary marla = Evaluate(spec, *learned, eval);
  std::optional<EvalSummary> best;
  for (double p : ps) {
    auto baseline = MakePolicy(kind + ":" + std::to_string(p), baseline_spec, 77);
    EvalSummary s = Evaluate(baseline_spec, *baseline, eval);
    if (!best || s.bayes_risk.mean < best->bayes_risk.mean) best = std::move(s);
  }
  const MeanCi d = PairedDifference(marla, *best);
  std::printf("MARLA %.4f ± %.4f after %llu agent-steps in %.0f s; best %s %.4f ± %.4f (%s); paired %+.4f ± %.4f\n",
              marla.bayes_risk.mean, marla.bayes_risk.ci95, static_cast<unsigned long long>(report.agent_steps),
              report.wall_seconds, kind.c_str(), best->bayes_risk.mean, best->bayes_risk.ci95, best->policy.c_str(),
              d.mean, d.ci95);
  EXPECT_LT(d.mean + d.ci95, 0.0);
  fs::remove_all(dir);
}

// M = 5, K = 2 independent, LAST_ACTION, c = 0.01, LEARNED declarations, every PPO default:
// the learned team must beat the best fusion team on the same channel, i.e. it must have
// learned more from the messages than a peer's declaration.
TEST(LearningTest, LearnedTeamBeatsTheBestFusionTeam) {
  ExpectLearnedTeamBeats(R"(
    seed: 1
    env { num_processes: 5 sampling_cost: 0.01 messages: LAST_ACTION declaration: LEARNED }
  )",
                         MARLA_LEARNING_TEST_STEPS, "fusion", {0.8, 0.85, 0.9, 0.93, 0.95});
}

TEST(LearningTest, AnEnvOnlyConfigLearnsTheDefaultScenario) {
  // `env { }`: M = 10, K = 2 independent, LAST_ACTION, c = 0.01, ARGMAX_POSTERIOR declarations,
  // and every PPO default, against the best threshold team without messages.
  ExpectLearnedTeamBeats("env { }", MARLA_DEFAULT_SCENARIO_TEST_STEPS, "threshold", {0.7, 0.8, 0.9, 0.95});
}

}  // namespace
}  // namespace marla
