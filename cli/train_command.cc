#include "cli/train_command.h"

#include <unistd.h>

#include <atomic>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <utility>

#include "cli/eval_command.h"
#include "cli/local_cluster.h"
#include "cli/trainer.h"
#include "comparison/eval_report.h"
#include "comparison/make_policy.h"
#include "env/config.h"
#include "learner/run_directory.h"
#include "process/checkpoint_file.h"
#include "process/stop_signal.h"

namespace marla {
namespace {

// Whether a code rule's code (fusion-code, fusion-code-compact, pooled-code) fits the scenario (the rule
// says why not by throwing).
bool CodeFits(const std::string& kind, const EnvSpec& spec) {
  try {
    MakePolicy(kind + ":0.9", spec, 0);
    return true;
  } catch (const PolicySpecError&) {
    return false;
  }
}

// The trained team against the classical baselines, on held-out episodes (seed + 1000):
// final.ckpt acting greedily (the deployed team) and sampling (as it trained), best.ckpt when
// validation chose it; the table's paired column is against the best decentralized classical
// rule, and a verdict line per trained policy against the best fusion, aif and aif-echo (under
// LEARNED_SYMBOLS, the code rules).
void PrintComparison(const ExperimentConfig& config, const std::string& final_checkpoint, int64_t episodes) {
  const EnvSpec spec = MakeEnvSpec(config.env());
  struct Entry {
    std::string policy;
    bool greedy;
  };
  std::vector<Entry> policies = {{"checkpoint:" + final_checkpoint, true}, {"checkpoint:" + final_checkpoint, false}};
  // With validation on, best.ckpt was chosen on other episodes than these: show it too.
  const auto best = std::filesystem::path(final_checkpoint).parent_path() / "best.ckpt";
  if (config.runtime().validation_episodes() > 0 && std::filesystem::exists(best)) {
    policies.push_back({"checkpoint:" + best.string(), config.runtime().validation_greedy()});
  }
  const size_t trained = policies.size();
  std::string classical = "threshold:0.7,0.8,0.9,0.95,0.99";
  if (spec.messages == LEARNED_SYMBOLS) {
    // fusion and aif send symbol 0 and read nothing here: the rules that talk are the code
    // rules, where the scenario holds their code.
    for (const std::string kind : {"fusion-code", "fusion-code-compact", "pooled-code"}) {
      if (CodeFits(kind, spec)) classical += "," + kind + ":0.7,0.8,0.9,0.95,0.99";
    }
  } else if (spec.messages != NONE) {
    classical += ",fusion:0.7,0.8,0.9,0.95,0.99,aif:0.9,0.95,0.97,0.99,aif-echo:0.9,0.93,0.95,0.97,0.99";
  }
  for (const auto& p : ExpandSweep(classical + ",pooled:0.8,0.9,0.95,0.99")) policies.push_back({p, false});
  std::vector<EvalSummary> rows;
  for (const auto& [name, greedy] : policies) {
    auto policy = MakePolicy(name, spec, config.seed() + 1000, greedy);
    EvalOptions eval;
    eval.episodes = episodes;
    eval.seed = config.seed() + 1000;  // held-out episodes, not the training streams
    rows.push_back(Evaluate(spec, *policy, eval));
  }
  // The paired column is against the best decentralized classical rule: the bar to beat.
  const int reference = BestDecentralized(rows, trained);
  std::cout << FormatEvalTable(spec, rows, BestByBayesRisk(rows), reference);
  if (reference < 0) return;
  // A verdict against the best P of each rule that talks (fusion, the paper's bar; aif; and
  // aif-echo, the best decentralized rule here), or else the best decentralized rule (threshold
  // without messages).
  std::vector<int> bars;
  for (const char* kind : {"fusion", "aif", "aif-echo", "fusion-code", "fusion-code-compact", "pooled-code"}) {
    if (const int bar = BestOfKind(rows, kind, trained); bar >= 0) bars.push_back(bar);
  }
  if (bars.empty()) bars.push_back(reference);
  for (size_t i = 0; i < trained; ++i) {
    for (const int bar : bars) {
      const MeanCi d = PairedDifference(rows[i], rows[bar]);
      const char* verdict = d.mean + d.ci95 < 0 ? "ahead of" : d.mean - d.ci95 > 0 ? "behind" : "level with";
      std::printf("%s is %s %s: %+.4f ± %.4f Bayes risk, paired, 95%% CI\n", rows[i].policy.c_str(), verdict,
                  rows[bar].policy.c_str(), d.mean, d.ci95);
    }
  }
}

}  // namespace

CLI::App* AddTrainCommand(CLI::App& app, TrainCommandOptions& o) {
  CLI::App* cmd = app.add_subcommand(
      "train",
      "Train MARLA (PPO, shared actor, centralized critic) on a scenario, then evaluate the learned team "
      "against the classical baselines on the same episodes. Ctrl-C stops cleanly with a final checkpoint.");
  auto* config = cmd->add_option("--config", o.config_path, "Experiment config (env and optional ppo sections)")
                     ->check(CLI::ExistingFile);
  cmd->add_option("--run-dir", o.run_dir, "Run directory (default runs/<config name>-<time>)");
  auto* resume =
      cmd->add_option("--resume", o.resume_dir, "Continue the run in this directory from its last checkpoint")
          ->check(CLI::ExistingDirectory);
  config->excludes(resume);
  cmd->add_option("--steps", o.steps, "Agent-steps to train in total (default: ppo.total_agent_steps)")
      ->check(CLI::Range(uint64_t{1}, uint64_t{1} << 50));
  cmd->add_option("--workers", o.workers,
                  "Rollout worker processes (marla-learner + N marla-worker on this machine); 0 runs the whole "
                  "loop in this process")
      ->capture_default_str()
      ->check(CLI::Range(0, 256));
  cmd->add_option("--learner-ranks", o.learner_ranks,
                  "Data-parallel learner processes (with --workers > 0): each takes a shard of every minibatch, "
                  "the gradients summed over them (torch.distributed Gloo); rank 0 talks to the workers")
      ->capture_default_str()
      ->check(CLI::Range(1, 64));
  cmd->add_option("--envs", o.envs_per_worker, "Environments per worker (default: the config's ppo.rollout_envs)")
      ->check(CLI::Range(1, 65536));
  cmd->add_option("--eval-episodes", o.eval_episodes, "Episodes of the final comparison (0: skip)")
      ->capture_default_str()
      ->check(CLI::Range(int64_t{0}, int64_t{10'000'000}));
  return cmd;
}

int RunTrainCommand(const TrainCommandOptions& o) {
  ExperimentConfig config;
  TrainOptions options;
  try {
    RunConfig run = LoadRunConfig(o.config_path, o.resume_dir, o.run_dir);
    config = std::move(run.config);
    options.run_dir = run.run_dir;
    options.resume = run.resume;
  } catch (const ConfigError& e) {
    std::cerr << "marla train: " << e.what() << "\n";
    return 2;
  } catch (const CheckpointError& e) {
    std::cerr << "marla train: " << e.what() << "\n";
    return 2;
  } catch (const std::invalid_argument& e) {
    std::cerr << "marla train: " << e.what() << "\n";
    return 2;
  }
  options.total_steps = o.steps;
  options.stop = &InstallStopOnSignals();
  std::fprintf(stderr, "marla train: run directory %s\n", options.run_dir.c_str());
  std::string final_checkpoint;
  bool stopped_early = false;
  if (o.learner_ranks > 1 && o.workers == 0) {
    std::cerr << "marla train: --learner-ranks " << o.learner_ranks << " needs --workers > 0\n";
    return 2;
  }
  if (o.workers > 0) {
    ClusterOptions cluster;
    cluster.workers = o.workers;
    cluster.config_path = o.config_path;
    cluster.run_dir = options.run_dir;
    cluster.resume = options.resume;
    cluster.steps = o.steps;
    cluster.envs_per_worker = o.envs_per_worker;
    cluster.learner_ranks = o.learner_ranks;
    cluster.stop = options.stop;
    std::fprintf(stderr, "marla train: learner%s + %d workers (worker logs in %s/logs)\n",
                 o.learner_ranks > 1 ? (" (" + std::to_string(o.learner_ranks) + " ranks)").c_str() : "", o.workers,
                 options.run_dir.c_str());
    const ClusterReport report = RunLocalCluster(cluster);
    if (report.exit_code != 0) {
      std::fprintf(stderr, "marla train: %s\n", report.message.c_str());
      return report.exit_code;
    }
    if (!report.message.empty()) std::fprintf(stderr, "marla train: %s\n", report.message.c_str());
    stopped_early = report.stopped_early;
    final_checkpoint = (std::filesystem::path(options.run_dir) / "final.ckpt").string();
  } else {
    ProgressLine progress(stderr, isatty(STDERR_FILENO));
    options.on_update = [&](const TrainProgress& p) { progress.Update(p); };
    const TrainReport report = TrainInProcess(config, options);
    progress.Finish();
    std::fprintf(stderr, "marla train: %llu agent-steps, %llu updates in %s%s; final checkpoint %s\n",
                 static_cast<unsigned long long>(report.agent_steps), static_cast<unsigned long long>(report.updates),
                 FormatDuration(report.wall_seconds).c_str(), report.stopped_early ? " (stopped)" : "",
                 report.final_checkpoint.c_str());
    stopped_early = report.stopped_early;
    final_checkpoint = report.final_checkpoint;
  }
  if (o.eval_episodes > 0 && !stopped_early) PrintComparison(config, final_checkpoint, o.eval_episodes);
  return 0;
}

}  // namespace marla
