#include "cli/experiment.h"

#include <google/protobuf/text_format.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <thread>

#include "cli/local_cluster.h"
#include "cli/trainer.h"
#include "common/checkpoint_file.h"
#include "common/config.h"
#include "common/progress.h"
#include "common/subprocess.h"
#include "rollout_worker/eval_report.h"
#include "rollout_worker/make_policy.h"

#ifndef MARLA_SOURCE_DIR
#define MARLA_SOURCE_DIR "."
#endif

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

// "0.01" → "c0.01": a directory name for a cost that reads back as the same number.
std::string CostTag(double cost) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "c%g", cost);
  return buffer;
}

json ReadJson(const fs::path& path) {
  std::ifstream in(path);
  return json::parse(in);  // throws json::exception for a missing or broken file
}

std::string Quote(const std::string& s) { return "'" + s + "'"; }

struct CellKey {
  const SuiteScenario* scenario;
  const SuiteVariant* variant;
  double cost;
  int seed;
  fs::path dir;
  std::string Label() const {
    return scenario->name() + " / " + variant->name() + " / c=" + CostTag(cost).substr(1) + " / seed " +
           std::to_string(seed);
  }
};

// The config a cell trains with: the scenario's, at the cell's cost and seed, changed as the
// variant says. The warm start's P is filled in later (it depends on evaluations).
ExperimentConfig CellConfig(const CellKey& cell) {
  ExperimentConfig config = cell.scenario->config();
  config.set_name(cell.scenario->name() + "-" + cell.variant->name() + "-" + CostTag(cell.cost) + "-s" +
                  std::to_string(cell.seed));
  config.set_seed(static_cast<uint64_t>(cell.seed));
  EnvConfig& env = *config.mutable_env();
  env.set_sampling_cost(cell.cost);
  if (cell.variant->has_messages()) env.set_messages(cell.variant->messages());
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
    for (const char* kind : {"threshold", "fusion", "aif", "pooled"}) suite.add_classical(kind);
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
    if (s.variant_size() == 0) Fail(path, where + ".variant", "(none)", "list at least one variant");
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

int RunExperiment(const ExperimentOptions& o) {
  ExperimentSuite suite;
  try {
    suite = LoadExperimentSuite(o.suite_path);
  } catch (const ConfigError& e) {
    std::fprintf(stderr, "marla experiment: %s\n", e.what());
    return 2;
  }
  const fs::path out(o.out_dir);
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) {
    std::fprintf(stderr, "marla experiment: cannot create %s: %s\n", o.out_dir.c_str(), ec.message().c_str());
    return 2;
  }
  {
    std::string text;
    google::protobuf::TextFormat::PrintToString(suite, &text);
    const fs::path copy = out / "suite.textproto";
    if (fs::exists(copy)) {
      ExperimentSuite previous;
      try {
        ParseTextMessage(ReadConfigFile(copy.string()), copy.string(), &previous);
      } catch (const ConfigError&) {
      }
      if (previous.SerializeAsString() != suite.SerializeAsString()) {
        std::fprintf(stderr, "marla experiment: %s holds a different suite (%s); use another --out or remove it\n",
                     o.out_dir.c_str(), previous.name().c_str());
        return 2;
      }
    }
    WriteFileAtomically(copy.string(), text);
  }
  const std::vector<std::string> kinds(suite.classical().begin(), suite.classical().end());
  const auto started = Clock::now();

  // 1. The classical policies of every scenario and cost, on the evaluation episodes.
  json classical = json::object();
  for (const auto& scenario : suite.scenario()) {
    for (double cost : suite.sampling_cost()) {
      const fs::path file = out / "classical" / scenario.name() / (CostTag(cost) + ".json");
      json rows;
      try {
        rows = ReadJson(file);
      } catch (const json::exception&) {
        ExperimentConfig config = scenario.config();
        config.mutable_env()->set_sampling_cost(cost);
        const EnvSpec spec = MakeEnvSpec(config.env(), scenario.name());
        const auto t0 = Clock::now();
        rows = EvaluateClassical(spec, suite, kinds, suite.eval_episodes());
        fs::create_directories(file.parent_path());
        WriteFileAtomically(file.string(), rows.dump(1) + "\n");
        std::fprintf(stderr, "classical %s c=%g: %zu kinds x %d P in %s\n", scenario.name().c_str(), cost, rows.size(),
                     suite.classical_p_size(),
                     FormatDuration(std::chrono::duration<double>(Clock::now() - t0).count()).c_str());
      }
      classical[scenario.name()][CostTag(cost)] = rows;
    }
  }

  // 2. The cells.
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
  json results = json::array();
  int done = 0, skipped = 0, trained = 0;
  double training_seconds = 0;
  // The ETA counts only cells still to train: finished ones anywhere in the order are skipped.
  const auto to_train = static_cast<int>(std::count_if(
      cells.begin(), cells.end(), [](const CellKey& cell) { return !fs::exists(cell.dir / "result.json"); }));
  for (const CellKey& cell : cells) {
    const fs::path result_file = cell.dir / "result.json";
    try {
      results.push_back(ReadJson(result_file));
      ++done;
      ++skipped;
      continue;
    } catch (const json::exception&) {
    }
    if (o.stop && o.stop->load()) break;
    ExperimentConfig config = CellConfig(cell);
    const EnvSpec spec = MakeEnvSpec(config.env(), cell.Label());
    if (cell.variant->has_warm_start_kind()) {
      // The best P of that kind for this cell's own team (a single agent's best P is not the
      // pair's), on episodes apart from the evaluation ones.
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
      config.mutable_ppo()->set_warm_start(BestSpec(rows));
    }
    const fs::path run_dir = cell.dir / "run";
    const fs::path config_file = cell.dir / "config.textproto";
    fs::create_directories(cell.dir);
    WriteFileAtomically(config_file.string(), ConfigToText(config));
    bool resume = false;
    try {
      ReadLatestCheckpoint(run_dir.string());
      resume = true;
    } catch (const CheckpointError&) {
      fs::remove_all(run_dir, ec);  // nothing usable: start the cell over
    }
    std::fprintf(stderr, "[%d/%zu] %s: %s%s ...\n", done + 1, cells.size(), cell.Label().c_str(),
                 resume ? "resuming" : "training",
                 config.ppo().has_warm_start() ? (" (warm start " + config.ppo().warm_start() + ")").c_str() : "");
    const auto t0 = Clock::now();
    bool stopped = false;
    if (suite.workers() > 0) {
      ClusterOptions cluster;
      cluster.workers = suite.workers();
      cluster.config_path = config_file.string();
      cluster.run_dir = run_dir.string();
      cluster.resume = resume;
      cluster.steps = static_cast<uint64_t>(suite.agent_steps());
      cluster.stop = o.stop;
      fs::create_directories(run_dir / "logs");
      cluster.learner_output = (run_dir / "logs" / "learner.out").string();
      const ClusterReport report = RunLocalCluster(cluster);
      if (report.exit_code != 0) {
        std::fprintf(stderr, "marla experiment: %s failed: %s (logs in %s)\n", cell.Label().c_str(),
                     report.message.c_str(), (run_dir / "logs").c_str());
        return 1;
      }
      stopped = report.stopped_early;
    } else {
      TrainOptions train;
      train.run_dir = run_dir.string();
      train.resume = resume;
      train.total_steps = static_cast<uint64_t>(suite.agent_steps());
      train.stop = o.stop;
      stopped = TrainInProcess(config, train).stopped_early;
    }
    if (stopped) break;
    const double seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    training_seconds += seconds;
    ++trained;
    const Checkpoint final_checkpoint = ReadLatestCheckpoint(run_dir.string());
    auto policy = MakePolicy("checkpoint:" + run_dir.string(), spec, suite.eval_seed());
    EvalOptions eval;
    eval.episodes = suite.eval_episodes();
    eval.seed = suite.eval_seed();
    json result;
    result["scenario"] = cell.scenario->name();
    result["variant"] = cell.variant->name();
    result["sampling_cost"] = cell.cost;
    result["seed"] = cell.seed;
    result["warm_start"] = config.ppo().warm_start();
    result["agent_steps"] = final_checkpoint.agent_steps();
    result["updates"] = final_checkpoint.updates();
    result["train_wall_seconds"] = final_checkpoint.wall_seconds();
    const std::string run_dir_in_suite = fs::relative(run_dir, out).string();
    result["run_dir"] = run_dir_in_suite;
    result["eval"] = EvalSummaryToJson(Evaluate(spec, *policy, eval));
    result["eval"]["scenario"] = spec.Describe();
    // Named relative to the suite's directory, so results stay true when it is moved or copied.
    result["eval"]["policy"] = "checkpoint:" + run_dir_in_suite;
    WriteFileAtomically(result_file.string(), result.dump(1) + "\n");
    results.push_back(result);
    ++done;
    const double per_cell = training_seconds / trained;
    std::fprintf(stderr, "[%d/%zu] %s: Bayes risk %.4f ± %.4f, %llu agent-steps in %s | suite %s elapsed, ETA %s\n",
                 done, cells.size(), cell.Label().c_str(), result["eval"]["bayes_risk"].get<double>(),
                 result["eval"]["bayes_risk_ci95"].get<double>(),
                 static_cast<unsigned long long>(final_checkpoint.agent_steps()), FormatDuration(seconds).c_str(),
                 FormatDuration(std::chrono::duration<double>(Clock::now() - started).count()).c_str(),
                 FormatDuration(per_cell * std::max(0, to_train - trained)).c_str());
  }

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
  all["classical"] = classical;
  all["cells"] = results;
  all["complete"] = done == static_cast<int>(cells.size());
  WriteFileAtomically((out / "results.json").string(), all.dump(1) + "\n");
  std::fprintf(stderr, "marla experiment: %d/%zu cells done (%d from an earlier run), results in %s\n", done,
               cells.size(), skipped, (out / "results.json").c_str());
  if (done != static_cast<int>(cells.size())) {
    std::fprintf(stderr, "marla experiment: stopped; run the same command again to continue\n");
    return 130;
  }
  if (o.report) {
    const fs::path script = fs::path(MARLA_SOURCE_DIR) / "deploy" / "experiments" / "report.py";
    const std::vector<std::string> argv = {"/usr/bin/python3", script.string(), out.string()};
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
  }
  return 0;
}

}  // namespace marla
