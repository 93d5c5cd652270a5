#include "cli/experiment_cells.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <memory>
#include <stdexcept>

#include "cli/local_cluster.h"
#include "cli/trainer.h"
#include "comparison/eval_report.h"
#include "comparison/make_policy.h"
#include "env/config.h"
#include "process/checkpoint_file.h"
#include "process/progress.h"

namespace marla {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

json ReadJson(const fs::path& path) {
  std::ifstream in(path);
  return json::parse(in);  // throws json::exception for a missing or broken file
}

// Evaluates kind:P for every P of the suite; kinds the spec cannot run (fusion without a
// channel) are skipped. Returns {"kind": [summary json...]}.
json EvaluateClassical(const EnvSpec& spec, const ExperimentSuite& suite, const std::vector<std::string>& kinds,
                       int64_t episodes) {
  json out = json::object();
  for (const auto& kind : kinds) {
    json rows = json::array();
    for (double p : suite.classical_p()) {
      char name[64];
      std::snprintf(name, sizeof name, "%s:%g", kind.c_str(), p);
      std::unique_ptr<TeamPolicy> policy;
      try {
        policy = MakePolicy(name, spec, suite.eval_seed());
      } catch (const PolicySpecError&) {
        break;  // this kind does not apply here
      }
      EvalOptions eval;
      eval.episodes = episodes;
      eval.seed = suite.eval_seed();
      json row = EvalSummaryToJson(Evaluate(spec, *policy, eval));
      row["p"] = p;
      rows.push_back(row);
    }
    if (!rows.empty()) out[kind] = rows;
  }
  return out;
}

// The policy string ("kind:P") of the row with the lowest Bayes risk.
std::string BestSpec(const json& rows) {
  const auto best = std::min_element(rows.begin(), rows.end(), [](const json& a, const json& b) {
    return a["bayes_risk"].get<double>() < b["bayes_risk"].get<double>();
  });
  return best == rows.end() ? "" : (*best)["policy"].get<std::string>();
}

// The warm start of a cell whose variant names a kind: that kind's best P for this cell's own
// team (a single agent's best P is not the pair's), on episodes apart from the evaluation ones.
// Kept in the cost's directory, shared by its seeds.
std::string WarmStartSpec(const CellKey& cell, const EnvSpec& spec, const ExperimentSuite& suite) {
  const fs::path warm_file = cell.dir.parent_path() / "warm_start.json";
  json rows;
  try {
    rows = ReadJson(warm_file);
  } catch (const json::exception&) {
    ExperimentSuite probe = suite;
    probe.set_eval_seed(suite.eval_seed() + 1);
    rows = EvaluateClassical(spec, probe, {cell.variant->warm_start_kind()},
                             std::min<int64_t>(suite.eval_episodes(), 5000))[cell.variant->warm_start_kind()];
    fs::create_directories(warm_file.parent_path());
    WriteFileAtomically(warm_file.string(), rows.dump(1) + "\n");
  }
  return BestSpec(rows);
}

// Trains the cell's run directory to the suite's agent-steps with local workers, or in this
// process without them: kDone when trained, kStopped when stopped early, kFailed (reported on
// stderr) when the local cluster failed.
CellOutcome::Status TrainCell(const CellKey& cell, const ExperimentConfig& config, const fs::path& config_file,
                              bool resume, const ExperimentSuite& suite, const std::atomic<bool>* stop) {
  const fs::path run_dir = cell.dir / "run";
  if (suite.workers() == 0) {
    TrainOptions train;
    train.run_dir = run_dir.string();
    train.resume = resume;
    train.total_steps = static_cast<uint64_t>(suite.agent_steps());
    train.stop = stop;
    return TrainInProcess(config, train).stopped_early ? CellOutcome::kStopped : CellOutcome::kDone;
  }
  ClusterOptions cluster;
  cluster.workers = suite.workers();
  cluster.config_path = config_file.string();
  cluster.run_dir = run_dir.string();
  cluster.resume = resume;
  cluster.steps = static_cast<uint64_t>(suite.agent_steps());
  cluster.stop = stop;
  fs::create_directories(run_dir / "logs");
  cluster.learner_output = (run_dir / "logs" / "learner.out").string();
  const ClusterReport report = RunLocalCluster(cluster);
  if (report.exit_code != 0) {
    std::fprintf(stderr, "marla experiment: %s failed: %s (logs in %s)\n", cell.Label().c_str(), report.message.c_str(),
                 (run_dir / "logs").c_str());
    return CellOutcome::kFailed;
  }
  return report.stopped_early ? CellOutcome::kStopped : CellOutcome::kDone;
}

// The classical kinds x P of one scenario and cost, from OUT/classical/<scenario>/c<cost>.json
// or evaluated and written there ({kind: [summary...]}).
json ClassicalRows(const SuiteScenario& scenario, double cost, const ExperimentSuite& suite, const fs::path& out) {
  const fs::path file = out / "classical" / scenario.name() / (CostTag(cost) + ".json");
  try {
    return ReadJson(file);
  } catch (const json::exception&) {
  }
  const std::vector<std::string> kinds(suite.classical().begin(), suite.classical().end());
  const auto t0 = Clock::now();
  json rows = EvaluateClassical(ScenarioSpec(scenario, cost), suite, kinds, suite.eval_episodes());
  fs::create_directories(file.parent_path());
  WriteFileAtomically(file.string(), rows.dump(1) + "\n");
  std::fprintf(stderr, "classical %s c=%g: %zu kinds x %d P in %s\n", scenario.name().c_str(), cost, rows.size(),
               suite.classical_p_size(),
               FormatDuration(std::chrono::duration<double>(Clock::now() - t0).count()).c_str());
  return rows;
}

// The suite's evaluation episodes.
EvalOptions SuiteEpisodes(const ExperimentSuite& suite) {
  EvalOptions eval;
  eval.episodes = suite.eval_episodes();
  eval.seed = suite.eval_seed();
  return eval;
}

// The best decentralized rule's summary on the evaluation episodes, its per-episode risks
// included: read from `file` when it holds that rule on those episodes, else played and written
// there.
EvalSummary BestRuleEpisodes(const std::string& best, const EnvSpec& spec, const ExperimentSuite& suite,
                             const fs::path& file) {
  EvalSummary rule;
  try {
    const json kept = ReadJson(file);
    if (kept.at("policy") == best && kept.at("seed") == suite.eval_seed() &&
        kept.at("episodes") == suite.eval_episodes() &&
        kept.at("episode_bayes_risk").size() == static_cast<size_t>(suite.eval_episodes())) {
      rule.policy = best;
      rule.episodes = suite.eval_episodes();
      rule.bayes_risk.mean = kept.at("bayes_risk").get<double>();
      rule.episode_bayes_risk = kept.at("episode_bayes_risk").get<std::vector<double>>();
      return rule;
    }
  } catch (const json::exception&) {
  }
  rule = Evaluate(spec, *MakePolicy(best, spec, suite.eval_seed()), SuiteEpisodes(suite));
  const json kept = {{"policy", best},
                     {"seed", suite.eval_seed()},
                     {"episodes", suite.eval_episodes()},
                     {"bayes_risk", rule.bayes_risk.mean},
                     {"episode_bayes_risk", rule.episode_bayes_risk}};
  WriteFileAtomically(file.string(), kept.dump() + "\n");
  return rule;
}

// The team minus the best decentralized rule of its scenario's grid at the cell's cost, episode
// by episode on the evaluation episodes (the rule played again on them: the same draws, so the
// episodes' luck cancels): {"policy", "bayes_risk" (the rule's), "minus", "minus_ci95"}. Null
// when the cell's team is not the scenario's (a variant keeping fewer agents) or no
// decentralized rule ran.
json PairedWithBestRule(const CellKey& cell, const EvalSummary& team, const ExperimentSuite& suite,
                        const fs::path& out) {
  const EnvSpec spec = ScenarioSpec(*cell.scenario, cell.cost);
  if (static_cast<int>(team.agents.size()) != spec.num_agents) return nullptr;
  const json rows = ClassicalRows(*cell.scenario, cell.cost, suite, out);
  std::string best;
  double best_risk = 0;
  for (const std::string& kind : suite.classical()) {  // in the suite's order: ties go to the first kind
    if (!rows.contains(kind)) continue;
    for (const json& row : rows[kind]) {
      if (row.value("centralized", false)) continue;
      const double risk = row["bayes_risk"].get<double>();
      if (best.empty() || risk < best_risk) {
        best = row["policy"].get<std::string>();
        best_risk = risk;
      }
    }
  }
  if (best.empty()) return nullptr;
  const EvalSummary rule = BestRuleEpisodes(
      best, spec, suite, out / "classical" / cell.scenario->name() / (CostTag(cell.cost) + ".best-rule.json"));
  const MeanCi minus = PairedDifference(team, rule);
  return {{"policy", best}, {"bayes_risk", rule.bayes_risk.mean}, {"minus", minus.mean}, {"minus_ci95", minus.ci95}};
}

// The cell's result.json: its final checkpoint (or, with suite.eval_best_checkpoint, its
// best.ckpt) evaluated on the suite's episodes.
json EvaluateCell(const CellKey& cell, const ExperimentConfig& config, const EnvSpec& spec,
                  const ExperimentSuite& suite, const fs::path& out) {
  const fs::path run_dir = cell.dir / "run";
  const Checkpoint final_checkpoint = ReadLatestCheckpoint(run_dir.string());
  const fs::path played = suite.eval_best_checkpoint() ? run_dir / "best.ckpt" : run_dir;
  if (suite.eval_best_checkpoint() && !fs::exists(played)) {
    // Validation runs at the periodic checkpoints only, never at the final one.
    throw std::runtime_error(cell.Label() + ": eval_best_checkpoint, but " + played.string() +
                             " is missing: the run made fewer updates than runtime.checkpoint_every (" +
                             std::to_string(config.runtime().checkpoint_every()) + ")");
  }
  auto policy = MakePolicy("checkpoint:" + played.string(), spec, suite.eval_seed(), suite.eval_greedy());
  json result;
  result["scenario"] = cell.scenario->name();
  result["variant"] = cell.variant->name();
  result["sampling_cost"] = cell.cost;
  result["seed"] = cell.seed;
  result["warm_start"] = config.ppo().warm_start();
  result["greedy"] = suite.eval_greedy();
  result["agent_steps"] = final_checkpoint.agent_steps();
  result["updates"] = final_checkpoint.updates();
  result["train_wall_seconds"] = final_checkpoint.wall_seconds();
  if (suite.eval_best_checkpoint()) {
    const Checkpoint best = ReadCheckpoint(played.string());
    result["best_checkpoint_updates"] = best.updates();
    result["best_checkpoint_validation_bayes_risk"] = best.best_bayes_risk();
  }
  const std::string run_dir_in_suite = fs::relative(run_dir, out).string();
  result["run_dir"] = run_dir_in_suite;
  const EvalSummary team = Evaluate(spec, *policy, SuiteEpisodes(suite));
  result["eval"] = EvalSummaryToJson(team);
  result["paired_with_best_rule"] = PairedWithBestRule(cell, team, suite, out);
  result["eval"]["scenario"] = spec.Describe();
  // Named relative to the suite's directory, so results stay true when it is moved or copied.
  result["eval"]["policy"] = "checkpoint:" + fs::relative(played, out).string();
  return result;
}

}  // namespace

std::string CostTag(double cost) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "c%g", cost);
  return buffer;
}

std::string CellKey::Label() const {
  return scenario->name() + " / " + variant->name() + " / c=" + CostTag(cost).substr(1) + " / seed " +
         std::to_string(seed);
}

EnvSpec ScenarioSpec(const SuiteScenario& scenario, double cost, const std::string& source) {
  ExperimentConfig config = scenario.config();
  config.mutable_env()->set_sampling_cost(cost);
  return MakeEnvSpec(config.env(), source.empty() ? scenario.name() : source);
}

ExperimentConfig CellConfig(const CellKey& cell) {
  ExperimentConfig config = cell.scenario->config();
  config.set_name(cell.scenario->name() + "-" + cell.variant->name() + "-" + CostTag(cell.cost) + "-s" +
                  std::to_string(cell.seed));
  config.set_seed(static_cast<uint64_t>(cell.seed));
  EnvConfig& env = *config.mutable_env();
  env.set_sampling_cost(cell.cost);
  if (cell.variant->has_messages()) {
    env.set_messages(cell.variant->messages());
    // The scenario's bits of another scheme mean nothing here.
    if (env.messages() != QUANTIZED_EVIDENCE) env.clear_evidence_bits();
    if (env.messages() != LEARNED_SYMBOLS) {
      env.clear_symbol_bits();
      env.clear_symbols_after_sample();
    }
  }
  if (cell.variant->has_evidence_bits()) env.set_evidence_bits(cell.variant->evidence_bits());
  if (cell.variant->has_symbol_bits()) env.set_symbol_bits(cell.variant->symbol_bits());
  if (cell.variant->agents() > 0 && env.agent_size() > cell.variant->agents()) {
    while (env.agent_size() > cell.variant->agents()) env.mutable_agent()->RemoveLast();
    // J has K + 1 entries; keep the first ones (J(w) for w up to the new K).
    while (env.terminal_cost_size() > cell.variant->agents() + 1) env.mutable_terminal_cost()->RemoveLast();
  }
  if (cell.variant->full_access()) {
    for (auto& agent : *env.mutable_agent()) agent.clear_processes();
  }
  config.mutable_ppo()->MergeFrom(cell.variant->ppo());
  return config;
}

std::vector<CellKey> ExpandCells(const ExperimentSuite& suite, const fs::path& out) {
  std::vector<CellKey> cells;
  for (const auto& scenario : suite.scenario()) {
    for (const auto& variant : scenario.variant()) {
      for (double cost : suite.sampling_cost()) {
        for (int seed = 1; seed <= suite.seeds(); ++seed) {
          cells.push_back(
              {&scenario, &variant, cost, seed,
               out / "cells" / scenario.name() / variant.name() / CostTag(cost) / ("seed" + std::to_string(seed))});
        }
      }
    }
  }
  return cells;
}

json ClassicalGrid(const ExperimentSuite& suite, const fs::path& out) {
  json classical = json::object();
  for (const auto& scenario : suite.scenario()) {
    for (double cost : suite.sampling_cost()) {
      classical[scenario.name()][CostTag(cost)] = ClassicalRows(scenario, cost, suite, out);
    }
  }
  return classical;
}

CellOutcome RunCell(const CellKey& cell, const ExperimentSuite& suite, const fs::path& out,
                    const std::atomic<bool>* stop, const std::string& progress) {
  CellOutcome outcome;
  const fs::path result_file = cell.dir / "result.json";
  try {
    outcome.result = ReadJson(result_file);
    outcome.status = CellOutcome::kDone;
    outcome.from_earlier_run = true;
    return outcome;
  } catch (const json::exception&) {
  }
  if (stop && stop->load()) return outcome;
  ExperimentConfig config = CellConfig(cell);
  const EnvSpec spec = MakeEnvSpec(config.env(), cell.Label());
  if (cell.variant->has_warm_start_kind()) config.mutable_ppo()->set_warm_start(WarmStartSpec(cell, spec, suite));
  const fs::path run_dir = cell.dir / "run";
  const fs::path config_file = cell.dir / "config.textproto";
  fs::create_directories(cell.dir);
  WriteFileAtomically(config_file.string(), ConfigToText(config));
  bool resume = false;
  try {
    ReadLatestCheckpoint(run_dir.string());
    resume = true;
  } catch (const CheckpointError&) {
    std::error_code ec;
    fs::remove_all(run_dir, ec);  // nothing usable: start the cell over
  }
  std::fprintf(stderr, "%s %s: %s%s ...\n", progress.c_str(), cell.Label().c_str(), resume ? "resuming" : "training",
               config.ppo().has_warm_start() ? (" (warm start " + config.ppo().warm_start() + ")").c_str() : "");
  const auto t0 = Clock::now();
  outcome.status = TrainCell(cell, config, config_file, resume, suite, stop);
  if (outcome.status != CellOutcome::kDone) return outcome;
  outcome.train_seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  outcome.result = EvaluateCell(cell, config, spec, suite, out);
  WriteFileAtomically(result_file.string(), outcome.result.dump(1) + "\n");
  return outcome;
}

}  // namespace marla
