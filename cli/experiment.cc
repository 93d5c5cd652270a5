#include "cli/experiment.h"

#include <google/protobuf/text_format.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "cli/experiment_cells.h"
#include "cli/find_script.h"
#include "comparison/make_policy.h"
#include "env/config.h"
#include "process/checkpoint_file.h"
#include "process/progress.h"
#include "process/subprocess.h"

namespace marla {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

[[noreturn]] void Fail(const std::string& source, const std::string& field, const std::string& value,
                       const std::string& why) {
  throw ConfigError(source + ": " + field + " = " + value + ": " + why);
}

bool SafeName(const std::string& name) {
  if (name.empty() || name.size() > 64) return false;
  for (char c : name) {
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '-' && c != '_' && c != '.') return false;
  }
  return name != "." && name != "..";
}

std::string Quote(const std::string& s) { return "'" + s + "'"; }

json Machine() {
  json m;
  m["cores"] = std::thread::hardware_concurrency();
  std::ifstream cpu("/proc/cpuinfo");
  for (std::string line; std::getline(cpu, line);) {
    if (line.rfind("model name", 0) == 0) {
      m["cpu"] = line.substr(line.find(':') + 2);
      break;
    }
  }
  char host[256] = {};
  gethostname(host, sizeof host - 1);
  m["host"] = host;
  return m;
}

// Creates the output directory and writes the suite as run to OUT/suite.textproto, refusing a
// directory that holds another suite (its cells would be mixed with this one's). False, with
// the reason on stderr, when it cannot.
bool ClaimOutputDirectory(const ExperimentSuite& suite, const std::string& out_dir) {
  const fs::path out(out_dir);
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) {
    std::fprintf(stderr, "marla experiment: cannot create %s: %s\n", out_dir.c_str(), ec.message().c_str());
    return false;
  }
  const fs::path copy = out / "suite.textproto";
  if (fs::exists(copy)) {
    ExperimentSuite previous;
    try {
      ParseTextMessage(ReadConfigFile(copy.string()), copy.string(), &previous);
    } catch (const ConfigError&) {
    }
    if (previous.SerializeAsString() != suite.SerializeAsString()) {
      std::fprintf(stderr, "marla experiment: %s holds a different suite (%s); use another --out or remove it\n",
                   out_dir.c_str(), previous.name().c_str());
      return false;
    }
    return true;  // already claimed (array tasks of one suite all get here at once)
  }
  std::string text;
  google::protobuf::TextFormat::PrintToString(suite, &text);
  WriteFileAtomically(copy.string(), text);
  return true;
}

struct CellsRun {
  json results = json::array();  // result.json of every finished cell, in the cells' order
  int done = 0, from_earlier_run = 0;
  bool failed = false;
};

// Runs the cells in order until all are done, one is stopped or one fails, printing each
// trained cell's result with the suite's elapsed time and an ETA.
CellsRun RunCells(const std::vector<CellKey>& cells, const ExperimentSuite& suite, const fs::path& out,
                  const std::atomic<bool>* stop, Clock::time_point started) {
  CellsRun run;
  int trained = 0;
  double training_seconds = 0;
  // The ETA counts only cells still to train: finished ones anywhere in the order are skipped.
  const auto to_train = static_cast<int>(std::count_if(
      cells.begin(), cells.end(), [](const CellKey& cell) { return !fs::exists(cell.dir / "result.json"); }));
  for (const CellKey& cell : cells) {
    char progress[48];
    std::snprintf(progress, sizeof progress, "[%d/%zu]", run.done + 1, cells.size());
    const CellOutcome outcome = RunCell(cell, suite, out, stop, progress);
    if (outcome.status == CellOutcome::kFailed) run.failed = true;
    if (outcome.status != CellOutcome::kDone) break;
    run.results.push_back(outcome.result);
    ++run.done;
    if (outcome.from_earlier_run) {
      ++run.from_earlier_run;
      continue;
    }
    training_seconds += outcome.train_seconds;
    ++trained;
    const json& result = outcome.result;
    std::fprintf(stderr, "[%d/%zu] %s: Bayes risk %.4f ± %.4f, %llu agent-steps in %s | suite %s elapsed, ETA %s\n",
                 run.done, cells.size(), cell.Label().c_str(), result["eval"]["bayes_risk"].get<double>(),
                 result["eval"]["bayes_risk_ci95"].get<double>(),
                 static_cast<unsigned long long>(result["agent_steps"].get<uint64_t>()),
                 FormatDuration(outcome.train_seconds).c_str(),
                 FormatDuration(std::chrono::duration<double>(Clock::now() - started).count()).c_str(),
                 FormatDuration(training_seconds / trained * std::max(0, to_train - trained)).c_str());
  }
  return run;
}

// OUT/results.json: the suite's settings, the machine, the classical grid and every finished cell.
json SuiteSummary(const ExperimentSuite& suite, const ExperimentOptions& o, const json& classical, const CellsRun& run,
                  size_t cells) {
  json all;
  all["suite"] = suite.name();
  all["suite_file"] = o.suite_path;
  all["command"] = "marla experiment --suite " + o.suite_path + " --out " + o.out_dir;
  all["machine"] = Machine();
  all["agent_steps"] = suite.agent_steps();
  all["seeds"] = suite.seeds();
  all["workers"] = suite.workers();
  all["eval_episodes"] = suite.eval_episodes();
  all["eval_seed"] = suite.eval_seed();
  all["eval_greedy"] = suite.eval_greedy();
  all["eval_best_checkpoint"] = suite.eval_best_checkpoint();
  all["classical"] = classical;
  // In the suite's order (the grid is keyed by name), each with its scheme: a report of a
  // scenario that trains nothing, and the comparison of schemes, read them from here.
  all["scenarios"] = json::array();
  for (const SuiteScenario& scenario : suite.scenario()) {
    const EnvSpec spec = ScenarioSpec(scenario, suite.sampling_cost(0));
    all["scenarios"].push_back({{"name", scenario.name()},
                                {"messages", MessageScheme_Name(spec.messages)},
                                {"message_bits", spec.message_bits()},
                                {"variants", scenario.variant_size()}});
    if (spec.symbols_after_sample) all["scenarios"].back()["symbols_after_sample"] = true;
  }
  all["cells"] = run.results;
  all["complete"] = run.done == static_cast<int>(cells);
  return all;
}

// Runs the report script on OUT (results.md, figures/, curves.json); 0, or 1 when it failed.
int RunReportScript(const std::string& script, const fs::path& out) {
  const std::vector<std::string> argv = {"/usr/bin/python3", script, out.string()};
  std::fprintf(stderr, "marla experiment: %s %s %s\n", argv[0].c_str(), argv[1].c_str(), argv[2].c_str());
  try {
    ChildProcess report = ChildProcess::Spawn(argv);
    report.WaitFor(std::chrono::hours(1));
    if (!report.status() || !ExitedCleanly(*report.status())) throw std::runtime_error("it failed");
  } catch (const std::exception& e) {
    std::fprintf(stderr,
                 "marla experiment: the report script: %s (it needs python3-matplotlib); the results "
                 "are in results.json, rerun the command above to draw them\n",
                 e.what());
    return 1;
  }
  return 0;
}

}  // namespace

ExperimentSuite LoadExperimentSuite(const std::string& path) {
  ExperimentSuite suite;
  ParseTextMessage(ReadConfigFile(path), path, &suite);
  if (!SafeName(suite.name())) Fail(path, "name", Quote(suite.name()), "must be 1-64 of [A-Za-z0-9_.-]");
  if (suite.scenario_size() == 0) Fail(path, "scenario", "(none)", "list at least one scenario");
  if (suite.sampling_cost_size() == 0) Fail(path, "sampling_cost", "(none)", "list at least one cost");
  for (double c : suite.sampling_cost()) {
    if (!std::isfinite(c) || c < 0) Fail(path, "sampling_cost", std::to_string(c), "must be finite and >= 0");
  }
  if (suite.seeds() < 1 || suite.seeds() > 100)
    Fail(path, "seeds", std::to_string(suite.seeds()), "must be in [1, 100]");
  if (suite.agent_steps() < 1) Fail(path, "agent_steps", std::to_string(suite.agent_steps()), "must be >= 1");
  if (suite.workers() < 0 || suite.workers() > 256)
    Fail(path, "workers", std::to_string(suite.workers()), "must be in [0, 256]");
  if (suite.eval_episodes() < 1 || suite.eval_episodes() > 10'000'000) {
    Fail(path, "eval_episodes", std::to_string(suite.eval_episodes()), "must be in [1, 10000000]");
  }
  if (suite.classical_size() == 0) {
    for (const char* kind : {"threshold", "fusion", "aif", "aif-echo", "pooled"}) suite.add_classical(kind);
  }
  if (suite.classical_p_size() == 0) {
    for (double p : {0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.98, 0.99, 0.995, 0.999}) suite.add_classical_p(p);
  }
  for (double p : suite.classical_p()) {
    if (!(p > 0 && p < 1)) Fail(path, "classical_p", std::to_string(p), "must be in (0, 1)");
  }
  std::set<std::string> scenario_names;
  for (int i = 0; i < suite.scenario_size(); ++i) {
    const SuiteScenario& s = suite.scenario(i);
    const std::string where = "scenario[" + std::to_string(i) + "]";
    if (!SafeName(s.name()) || !scenario_names.insert(s.name()).second) {
      Fail(path, where + ".name", Quote(s.name()), "must be 1-64 of [A-Za-z0-9_.-] and unique");
    }
    // A scenario with no variant trains nothing: it adds its classical grid (a message scheme no
    // team is trained on, drawn beside those that are). Its config must still be valid.
    if (s.variant_size() == 0) ScenarioSpec(s, suite.sampling_cost(0), path + ": " + where);
    std::set<std::string> variant_names;
    for (int j = 0; j < s.variant_size(); ++j) {
      const SuiteVariant& v = s.variant(j);
      const std::string vwhere = where + ".variant[" + std::to_string(j) + "]";
      if (!SafeName(v.name()) || !variant_names.insert(v.name()).second) {
        Fail(path, vwhere + ".name", Quote(v.name()), "must be 1-64 of [A-Za-z0-9_.-] and unique in its scenario");
      }
      if (v.agents() < 0) Fail(path, vwhere + ".agents", std::to_string(v.agents()), "must be >= 0");
      if (v.has_warm_start_kind() && v.ppo().has_warm_start()) {
        Fail(path, vwhere + ".warm_start_kind", Quote(v.warm_start_kind()), "give it or ppo.warm_start, not both");
      }
      // Every cell's config must be valid: check one per variant now, not hours into the run.
      CellKey key{&s, &v, suite.sampling_cost(0), 1, {}};
      const ExperimentConfig config = CellConfig(key);
      const EnvSpec spec = MakeEnvSpec(config.env(), path + ": " + vwhere);
      ValidatedPpoConfig(config.ppo(), path + ": " + vwhere);
      ValidatedRuntimeConfig(config.runtime(), path + ": " + vwhere);
      if (suite.eval_best_checkpoint() && config.runtime().validation_episodes() == 0) {
        Fail(path, where + ".config.runtime.validation_episodes", "0",
             "eval_best_checkpoint evaluates best.ckpt, which validation episodes must choose: set them");
      }
      if (v.has_warm_start_kind()) {
        try {
          MakePolicy(v.warm_start_kind() + ":0.9", spec, 1);
        } catch (const PolicySpecError& e) {
          Fail(path, vwhere + ".warm_start_kind", Quote(v.warm_start_kind()), e.what());
        }
      }
    }
  }
  return suite;
}

ExperimentSuite SelectCells(const ExperimentSuite& suite, const std::vector<std::string>& variants,
                            const std::vector<double>& sampling_costs) {
  auto named = [](const auto& list, const auto& value) {
    return std::find(list.begin(), list.end(), value) != list.end();
  };
  ExperimentSuite selected = suite;
  if (!variants.empty()) {
    selected.clear_scenario();
    std::set<std::string> kept_names;
    for (const SuiteScenario& s : suite.scenario()) {
      SuiteScenario kept = s;
      kept.clear_variant();
      for (const SuiteVariant& v : s.variant()) {
        if (!named(variants, v.name())) continue;
        *kept.add_variant() = v;
        kept_names.insert(v.name());
      }
      if (kept.variant_size() > 0) *selected.add_scenario() = kept;
    }
    for (const std::string& name : variants) {
      if (!kept_names.count(name)) {
        throw ConfigError("--only-variant " + Quote(name) + ": no scenario of suite '" + suite.name() + "' has it");
      }
    }
  }
  if (!sampling_costs.empty()) {
    for (double c : sampling_costs) {
      if (named(suite.sampling_cost(), c)) continue;
      char value[32];
      std::snprintf(value, sizeof value, "%g", c);
      throw ConfigError(std::string("--only-cost ") + value + ": suite '" + suite.name() +
                        "' does not list it in sampling_cost");
    }
    selected.clear_sampling_cost();
    for (double c : suite.sampling_cost()) {
      if (named(sampling_costs, c)) selected.add_sampling_cost(c);
    }
  }
  return selected;
}

int RunExperiment(const ExperimentOptions& o) {
  ExperimentSuite suite;
  try {
    suite = SelectCells(LoadExperimentSuite(o.suite_path), o.only_variants, o.only_costs);
  } catch (const ConfigError& e) {
    std::fprintf(stderr, "marla experiment: %s\n", e.what());
    return 2;
  }
  // Found before any training, so a missing script costs nothing but this message.
  std::string report_script;
  const bool whole_suite = o.cell < 0 && !o.list_cells;
  if (o.report && whole_suite) {
    try {
      report_script = FindScript("report.py", o.report_script);
    } catch (const ScriptNotFound& e) {
      std::fprintf(stderr,
                   "marla experiment: %s; give its path with --report-script (reports/report.py in "
                   "the sources), or --no-report\n",
                   e.what());
      return 2;
    }
  }
  if (!ClaimOutputDirectory(suite, o.out_dir)) return 2;
  const fs::path out(o.out_dir);
  const auto started = Clock::now();
  const std::vector<CellKey> cells = ExpandCells(suite, out);
  if (o.list_cells) {
    for (size_t i = 0; i < cells.size(); ++i) std::printf("%zu\t%s\n", i, cells[i].Label().c_str());
    return 0;
  }
  if (!whole_suite) {
    if (o.cell >= static_cast<int>(cells.size())) {
      std::fprintf(stderr, "marla experiment: --cell %d: the suite has %zu cells (0 to %zu)\n", o.cell, cells.size(),
                   cells.size() - 1);
      return 2;
    }
    const CellsRun run = RunCells({cells[static_cast<size_t>(o.cell)]}, suite, out, o.stop, started);
    if (run.failed) return 1;
    return run.done == 1 ? 0 : 130;
  }
  const json classical = ClassicalGrid(suite, out);
  const CellsRun run = RunCells(cells, suite, out, o.stop, started);
  if (run.failed) return 1;
  WriteFileAtomically((out / "results.json").string(),
                      SuiteSummary(suite, o, classical, run, cells.size()).dump(1) + "\n");
  std::fprintf(stderr, "marla experiment: %d/%zu cells done (%d from an earlier run), results in %s\n", run.done,
               cells.size(), run.from_earlier_run, (out / "results.json").c_str());
  if (run.done != static_cast<int>(cells.size())) {
    std::fprintf(stderr, "marla experiment: stopped; run the same command again to continue\n");
    return 130;
  }
  return o.report ? RunReportScript(report_script, out) : 0;
}

}  // namespace marla
