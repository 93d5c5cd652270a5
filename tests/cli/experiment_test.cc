// `marla experiment`: the suite file is checked before anything runs, and the smoke suite runs
// end to end with real learner and worker processes, stops cleanly on SIGTERM and resumes
// without redoing finished cells. Every wait is bounded.
#include "cli/experiment.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "cli/experiment_cells.h"
#include "env/config.h"
#include "process/subprocess.h"
#include "tests/test_util.h"

namespace marla {
namespace {

namespace fs = std::filesystem;
using marla::testing::TempDir;
using std::chrono::seconds;

std::string SuiteError(const std::string& text) {
  const fs::path file = TempDir("suite", /*create=*/true) / "suite.textproto";
  std::ofstream(file) << text;
  try {
    LoadExperimentSuite(file.string());
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

constexpr char kScenario[] = R"(scenario { name: "s" config { env { num_processes: 3 } } variant { name: "v" } } )";

// Without `classical`, a suite compares every cell with each rule, aif-echo (the strongest
// decentralized rule where peers share processes) included, so "the best decentralized rule" in
// its report is the best there is.
TEST(ExperimentSuiteTest, ASuiteWithoutClassicalKindsComparesWithEveryRule) {
  const fs::path file = TempDir("suite", /*create=*/true) / "suite.textproto";
  std::ofstream(file) << std::string("name: \"ok\" sampling_cost: 0.01 ") + kScenario;
  const ExperimentSuite suite = LoadExperimentSuite(file.string());
  const std::vector<std::string> kinds(suite.classical().begin(), suite.classical().end());
  EXPECT_EQ(kinds, (std::vector<std::string>{"threshold", "fusion", "aif", "aif-echo", "pooled"}));
  EXPECT_EQ(suite.classical_p_size(), 10);
}

TEST(ExperimentSuiteTest, BadSuitesAreRefusedNamingTheFieldAndValue) {
  EXPECT_EQ(SuiteError(std::string("name: \"ok\" sampling_cost: 0.01 ") + kScenario), "");
  EXPECT_NE(SuiteError(std::string("name: \"a/b\" sampling_cost: 0.01 ") + kScenario).find("name = 'a/b'"),
            std::string::npos);
  EXPECT_NE(SuiteError(std::string("name: \"ok\" ") + kScenario).find("sampling_cost"), std::string::npos);
  EXPECT_NE(SuiteError(std::string("name: \"ok\" sampling_cost: -1 ") + kScenario).find("sampling_cost = -1"),
            std::string::npos);
  EXPECT_NE(SuiteError(std::string("name: \"ok\" sampling_cost: 0.01 seeds: 0 ") + kScenario).find("seeds = 0"),
            std::string::npos);
  EXPECT_NE(SuiteError("name: \"ok\" sampling_cost: 0.01 scenario { name: \"s\" config { env { num_processes: 3 } } "
                       "variant { name: \"v\" } variant { name: \"v\" } }")
                .find("variant[1].name = 'v'"),
            std::string::npos);
  EXPECT_NE(SuiteError("name: \"ok\" sampling_cost: 0.01 scenario { name: \"s\" config { env { num_processes: 1 } } "
                       "variant { name: \"v\" } }")
                .find("num_processes"),
            std::string::npos);
  EXPECT_NE(SuiteError("name: \"ok\" sampling_cost: 0.01 scenario { name: \"s\" config { env { num_processes: 3 } } "
                       "variant { name: \"v\" warm_start_kind: \"magic\" } }")
                .find("warm_start_kind = 'magic'"),
            std::string::npos);
  EXPECT_NE(
      SuiteError("name: \"ok\" sampling_cost: 0.01 classical_p: 1.5 " + std::string(kScenario)).find("classical_p"),
      std::string::npos);
  EXPECT_NE(SuiteError("name: \"ok\" nonsense: 1").find("line 1"), std::string::npos);
  // best.ckpt is chosen on validation episodes: a suite that evaluates it must have them.
  EXPECT_NE(SuiteError(std::string("name: \"ok\" sampling_cost: 0.01 eval_best_checkpoint: true ") + kScenario)
                .find("scenario[0].config.runtime.validation_episodes = 0"),
            std::string::npos);
  EXPECT_EQ(SuiteError("name: \"ok\" sampling_cost: 0.01 eval_best_checkpoint: true scenario { name: \"s\" "
                       "config { env { num_processes: 3 } runtime { validation_episodes: 100 } } variant { name: "
                       "\"v\" } }"),
            "");
  // A variant's bits are the cell's, checked as the env's.
  EXPECT_NE(SuiteError("name: \"ok\" sampling_cost: 0.01 scenario { name: \"s\" config { env { num_processes: 3 } } "
                       "variant { name: \"v\" messages: QUANTIZED_EVIDENCE evidence_bits: 9 } }")
                .find("evidence_bits"),
            std::string::npos);
}

// A scenario without variants trains nothing (its classical grid only), and its config is
// checked all the same.
TEST(ExperimentSuiteTest, AScenarioWithoutVariantsIsCheckedAndHasNoCells) {
  const std::string rules_only = "scenario { name: \"rules\" config { env { num_processes: 3 messages: NONE } } }";
  EXPECT_EQ(SuiteError("name: \"ok\" sampling_cost: 0.01 " + rules_only), "");
  EXPECT_NE(SuiteError("name: \"ok\" sampling_cost: 0.01 scenario { name: \"s\" config { env { num_processes: 1 } } }")
                .find("num_processes"),
            std::string::npos);
  const fs::path file = TempDir("suite", /*create=*/true) / "suite.textproto";
  std::ofstream(file) << "name: \"ok\" sampling_cost: 0.01 seeds: 2 " + std::string(kScenario) + rules_only;
  const ExperimentSuite suite = LoadExperimentSuite(file.string());
  const std::vector<CellKey> cells = ExpandCells(suite, "out");
  ASSERT_EQ(cells.size(), 2u);
  for (const CellKey& cell : cells) EXPECT_EQ(cell.scenario->name(), "s");
}

// A variant sets the bits of its scheme: every cell of it trains with them.
TEST(ExperimentSuiteTest, AVariantSetsTheBitsOfItsScheme) {
  SuiteScenario scenario;
  scenario.set_name("s");
  scenario.mutable_config()->mutable_env()->set_num_processes(4);
  scenario.mutable_config()->mutable_env()->set_evidence_bits(3);
  SuiteVariant quantized, symbols, plain;
  quantized.set_messages(QUANTIZED_EVIDENCE);
  quantized.set_evidence_bits(2);
  symbols.set_messages(LEARNED_SYMBOLS);
  symbols.set_symbol_bits(3);
  plain.set_messages(QUANTIZED_EVIDENCE);
  const EnvConfig q = CellConfig({&scenario, &quantized, 0.01, 1, {}}).env();
  EXPECT_EQ(q.messages(), QUANTIZED_EVIDENCE);
  EXPECT_EQ(q.evidence_bits(), 2);
  const EnvConfig l = CellConfig({&scenario, &symbols, 0.01, 1, {}}).env();
  EXPECT_EQ(l.symbol_bits(), 3);
  EXPECT_FALSE(l.has_evidence_bits());  // the scenario's quantizer means nothing under learned symbols
  EXPECT_EQ(CellConfig({&scenario, &plain, 0.01, 1, {}}).env().evidence_bits(), 3);  // unset: the scenario's
}

TEST(ExperimentSuiteTest, EveryShippedSuiteIsValid) {
  int suites = 0;
  for (const auto& e : fs::directory_iterator(std::string(MARLA_SOURCE_DIR) + "/deploy/experiments")) {
    if (e.path().extension() != ".textproto") continue;
    EXPECT_NO_THROW(LoadExperimentSuite(e.path().string())) << e.path();
    ++suites;
  }
  EXPECT_GE(suites, 5);
}

// A selection keeps the named variants and costs, each cell as the whole suite has it, and
// refuses a name or cost the suite lacks, naming it.
TEST(ExperimentSuiteTest, SelectCellsKeepsTheNamedVariantsAndCosts) {
  const ExperimentSuite suite =
      LoadExperimentSuite(std::string(MARLA_SOURCE_DIR) + "/deploy/experiments/layouts-quick.textproto");
  const ExperimentSuite all = SelectCells(suite, {}, {});
  EXPECT_EQ(all.SerializeAsString(), suite.SerializeAsString());

  const ExperimentSuite selected = SelectCells(suite, {"marla-last-action"}, {0.005, 0.02});
  ASSERT_EQ(selected.scenario_size(), suite.scenario_size());
  for (int i = 0; i < selected.scenario_size(); ++i) {
    ASSERT_EQ(selected.scenario(i).variant_size(), 1);
    EXPECT_EQ(selected.scenario(i).variant(0).SerializeAsString(), suite.scenario(i).variant(0).SerializeAsString());
    EXPECT_EQ(selected.scenario(i).config().SerializeAsString(), suite.scenario(i).config().SerializeAsString());
  }
  ASSERT_EQ(selected.sampling_cost_size(), 2);
  EXPECT_EQ(selected.sampling_cost(0), 0.005);
  EXPECT_EQ(selected.sampling_cost(1), 0.02);
  EXPECT_EQ(selected.seeds(), suite.seeds());
  EXPECT_EQ(selected.agent_steps(), suite.agent_steps());

  // A variant only some scenarios have drops the others.
  ExperimentSuite uneven = suite;
  uneven.mutable_scenario(1)->mutable_variant(2)->set_name("only-here");
  const ExperimentSuite one = SelectCells(uneven, {"only-here"}, {});
  ASSERT_EQ(one.scenario_size(), 1);
  EXPECT_EQ(one.scenario(0).name(), suite.scenario(1).name());

  auto refusal = [&](const std::vector<std::string>& variants, const std::vector<double>& costs) -> std::string {
    try {
      SelectCells(suite, variants, costs);
    } catch (const ConfigError& e) {
      return e.what();
    }
    return "";
  };
  EXPECT_NE(refusal({"marla-typo"}, {}).find("--only-variant 'marla-typo'"), std::string::npos)
      << refusal({"marla-typo"}, {});
  EXPECT_NE(refusal({}, {0.03}).find("--only-cost 0.03"), std::string::npos) << refusal({}, {0.03});
}

std::string Read(const fs::path& path);

// The report script is found before any cell runs; a missing one is refused with exit code 2,
// naming the path tried: the one given, or share/marla/report.py beside the directory of a
// marla binary that has none there.
TEST(ExperimentReportScriptTest, AMissingScriptIsRefusedNamingThePathTriedBeforeAnythingRuns) {
  const fs::path dir = TempDir("report-script", /*create=*/true);
  const std::string suite = std::string(MARLA_SOURCE_DIR) + "/deploy/experiments/smoke.textproto";
  auto refusal = [&](const std::string& marla, std::vector<std::string> extra, const std::string& name) {
    std::vector<std::string> argv = {marla, "experiment", "--suite", suite, "--out", (dir / name).string()};
    argv.insert(argv.end(), extra.begin(), extra.end());
    const fs::path log = dir / (name + ".log");
    ChildProcess child = ChildProcess::Spawn(argv, log.string());
    EXPECT_TRUE(child.WaitFor(seconds(30))) << "it ran instead of refusing: " << Read(log);
    const int status = child.status().value_or(-1);
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 2) << DescribeWaitStatus(status) << "\n" << Read(log);
    EXPECT_FALSE(fs::exists(dir / name)) << "the output directory was made: " << Read(log);
    return Read(log);
  };
  const fs::path missing = dir / "nowhere" / "report.py";
  const std::string given =
      refusal(std::string(MARLA_BIN_DIR) + "/marla", {"--report-script", missing.string()}, "given");
  EXPECT_NE(given.find("report.py not found: tried " + missing.string()), std::string::npos) << given;
  EXPECT_NE(given.find("--report-script"), std::string::npos) << given;

  fs::create_directories(dir / "bin");
  fs::copy_file(std::string(MARLA_BIN_DIR) + "/marla", dir / "bin" / "marla");
  const std::string fallback = refusal((dir / "bin" / "marla").string(), {}, "default");
  // The executable's path as the kernel gives it (/proc/self/exe), symlinks resolved.
  const fs::path beside = fs::canonical(dir) / "share" / "marla" / "report.py";
  EXPECT_NE(fallback.find("report.py not found: tried " + beside.string()), std::string::npos) << fallback;
  fs::remove_all(dir);
}

// Runs `marla experiment` on the smoke suite; returns the wait status and the output.
struct SmokeRun {
  ChildProcess child;
  fs::path log;
};
SmokeRun StartSmoke(const fs::path& out, const fs::path& log) {
  fs::remove(log);
  return {ChildProcess::Spawn(
              {std::string(MARLA_BIN_DIR) + "/marla", "experiment", "--suite",
               std::string(MARLA_SOURCE_DIR) + "/deploy/experiments/smoke.textproto", "--out", out.string()},
              log.string()),
          log};
}
std::string Read(const fs::path& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}
std::vector<fs::path> Results(const fs::path& out) {
  std::vector<fs::path> found;
  if (!fs::exists(out / "cells")) return found;
  for (const auto& e : fs::recursive_directory_iterator(out / "cells")) {
    if (e.path().filename() == "result.json") found.push_back(e.path());
  }
  return found;
}

TEST(ExperimentSmokeTest, RunsEveryCellStopsOnSigtermAndResumesWithoutRedoingCells) {
  const fs::path dir = TempDir("experiment-smoke", /*create=*/true), out = dir / "out";
  // First run: stopped with SIGTERM once the first cell is done.
  SmokeRun first = StartSmoke(out, dir / "first.log");
  const auto deadline = std::chrono::steady_clock::now() + seconds(120);
  while (Results(out).empty() && first.child.running() && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_FALSE(Results(out).empty()) << Read(first.log);
  first.child.Signal(SIGTERM);
  ASSERT_TRUE(first.child.WaitFor(seconds(60))) << Read(first.log);
  const int status = *first.child.status();
  ASSERT_TRUE(WIFEXITED(status)) << DescribeWaitStatus(status);
  const std::vector<fs::path> before = Results(out);
  if (before.size() < 6) {
    EXPECT_EQ(WEXITSTATUS(status), 130) << Read(first.log);
    EXPECT_NE(Read(first.log).find("run the same command again"), std::string::npos) << Read(first.log);
  }
  std::map<fs::path, fs::file_time_type> written;
  for (const auto& p : before) written[p] = fs::last_write_time(p);

  // Second run: finishes, and the cells done before are not redone.
  SmokeRun second = StartSmoke(out, dir / "second.log");
  ASSERT_TRUE(second.child.WaitFor(seconds(240))) << Read(second.log);
  const std::string log = Read(second.log);
  ASSERT_TRUE(ExitedCleanly(*second.child.status())) << DescribeWaitStatus(*second.child.status()) << "\n" << log;
  EXPECT_NE(log.find("6/6 cells done (" + std::to_string(before.size()) + " from an earlier run)"), std::string::npos)
      << log;
  for (const auto& [path, time] : written) EXPECT_EQ(fs::last_write_time(path), time) << path << " was redone";

  std::ifstream in(out / "results.json");
  const nlohmann::json results = nlohmann::json::parse(in);
  EXPECT_TRUE(results.value("complete", false));
  EXPECT_TRUE(results.value("eval_greedy", false));
  ASSERT_EQ(results["cells"].size(), 6u);
  for (const auto& cell : results["cells"]) {
    EXPECT_GE(cell.value("agent_steps", 0u), 40000u) << cell.dump();
    EXPECT_EQ(cell["eval"].value("episodes", 0), 2000) << cell.dump();
    const double risk = cell["eval"].value("bayes_risk", -1.0);
    EXPECT_TRUE(risk > 0 && risk < 10) << cell.dump();
    EXPECT_FALSE(cell.value("warm_start", "").empty()) << "every smoke variant warm-starts: " << cell.dump();
    // The checkpoint is named relative to the suite's directory, so a copied suite stays true.
    const std::string run_dir = cell.value("run_dir", "");
    EXPECT_EQ(cell["eval"].value("policy", ""), "checkpoint:" + run_dir) << cell.dump();
    EXPECT_TRUE(fs::is_directory(out / run_dir)) << cell.dump();
    // The smoke suite evaluates greedy: the cell's risk is `marla eval --greedy`'s of its checkpoint.
    EXPECT_TRUE(cell.value("greedy", false)) << cell.dump();
    const fs::path cell_dir = (out / run_dir).parent_path(), greedy_json = dir / "greedy.json";
    ChildProcess eval = ChildProcess::Spawn(
        {std::string(MARLA_BIN_DIR) + "/marla", "eval", "--config", (cell_dir / "config.textproto").string(),
         "--policy", "checkpoint:" + (out / run_dir).string(), "--episodes", "2000", "--seed", "777", "--greedy",
         "--json", greedy_json.string()},
        (dir / "greedy.log").string());
    ASSERT_TRUE(eval.WaitFor(seconds(60))) << Read(dir / "greedy.log");
    ASSERT_TRUE(ExitedCleanly(*eval.status())) << Read(dir / "greedy.log");
    std::ifstream greedy_in(greedy_json);
    EXPECT_EQ(nlohmann::json::parse(greedy_in).value("bayes_risk", -2.0), risk) << cell.dump();
    const nlohmann::json& paired = cell["paired_with_best_rule"];
    if (cell.value("variant", "") == "single-agent") {
      EXPECT_EQ(cell["eval"]["agents"].size(), 1u);
      EXPECT_TRUE(paired.is_null()) << "a team of one is not paired with the pair's rule: " << cell.dump();
      continue;
    }
    // The team is paired with the best decentralized rule of its scenario's grid at its cost,
    // played again on the same episodes: the rule's risk is the grid's, to the last digit.
    ASSERT_TRUE(paired.is_object()) << cell.dump();
    const std::string rule = paired.value("policy", "");
    const std::string kind = rule.substr(0, rule.find(':'));
    EXPECT_TRUE(kind == "threshold" || kind == "fusion") << rule;
    double best = 1e9, grid_risk = -1;
    const auto& grid = results["classical"][cell.value("scenario", "")][CostTag(cell.value("sampling_cost", 0.0))];
    for (const char* k : {"threshold", "fusion"}) {
      for (const auto& row : grid[k]) {
        best = std::min(best, row.value("bayes_risk", 1e9));
        if (row.value("policy", "") == rule) grid_risk = row.value("bayes_risk", -1.0);
      }
    }
    EXPECT_EQ(paired.value("bayes_risk", -2.0), grid_risk) << cell.dump();
    EXPECT_EQ(grid_risk, best) << "not the best decentralized rule: " << cell.dump();
    EXPECT_NEAR(paired.value("minus", 1e9), risk - grid_risk, 1e-9) << cell.dump();
    EXPECT_GT(paired.value("minus_ci95", -1.0), 0) << cell.dump();
    // The rule's episodes, played once for the scenario and cost and read by its other cells.
    std::ifstream kept_in(out / "classical" / cell.value("scenario", "") /
                          (CostTag(cell.value("sampling_cost", 0.0)) + ".best-rule.json"));
    ASSERT_TRUE(kept_in.good()) << "no best-rule file for " << cell.dump();
    const nlohmann::json kept = nlohmann::json::parse(kept_in);
    EXPECT_EQ(kept.value("policy", ""), rule);
    EXPECT_EQ(kept.value("bayes_risk", -2.0), grid_risk);
    EXPECT_EQ(kept["episode_bayes_risk"].size(), 2000u);
  }
  // Every scenario in the suite's order with its scheme, the one that trains nothing included.
  ASSERT_EQ(results["scenarios"].size(), 2u) << results["scenarios"].dump();
  EXPECT_EQ(results["scenarios"][0].value("messages", ""), "LAST_ACTION");
  EXPECT_EQ(results["scenarios"][1].value("name", ""), "independent-m5-none");
  EXPECT_EQ(results["scenarios"][1].value("message_bits", -1), 0);
  EXPECT_EQ(results["scenarios"][1].value("variants", -1), 0);
  EXPECT_EQ(results["classical"]["independent-m5-none"]["c0.05"]["threshold"].size(), 5u);
  for (const char* kind : {"threshold", "fusion", "pooled"}) {
    EXPECT_EQ(results["classical"]["independent-m5"]["c0.01"][kind].size(), 5u) << kind;
  }
  // The report: tables and both figure formats.
  const std::string md = Read(out / "results.md");
  EXPECT_NE(md.find("Bayes risk vs sampling cost"), std::string::npos);
  EXPECT_NE(md.find("marla experiment --suite"), std::string::npos) << "the command belongs next to the numbers";
  // What deploy/experiments/publish.sh copies besides results.json and the suite.
  EXPECT_NE(Read(out / "curves.json").find("\"cells\""), std::string::npos) << "no training curves for publishing";
  // Two schemes: the comparison of bits per message, with the rules of the scenario that trains nothing.
  EXPECT_NE(md.find("Bayes risk against bits per message"), std::string::npos) << md;
  EXPECT_NE(md.find("No team is trained on this scenario"), std::string::npos) << md;
  EXPECT_NE(md.find("minus the best decentralized rule, paired"), std::string::npos) << md;
  for (const char* ext : {"png", "svg"}) {
    const fs::path f = out / "figures" / (std::string("bayes_risk_vs_bits.") + ext);
    EXPECT_TRUE(fs::exists(f) && fs::file_size(f) > 1000) << f;
  }
  for (const char* figure : {"risk_vs_cost", "error_vs_ass", "training"}) {
    for (const char* ext : {"png", "svg"}) {
      const fs::path f = out / "figures" / (std::string("independent-m5-") + figure + "." + ext);
      EXPECT_TRUE(fs::exists(f) && fs::file_size(f) > 1000) << f;
    }
  }
  fs::remove_all(dir);
}

// With eval_best_checkpoint a cell is judged by its best.ckpt, the checkpoint that did best on
// its run's validation episodes: the result names that file and its update, and its risk is
// `marla eval`'s of best.ckpt on the suite's episodes.
TEST(ExperimentBestCheckpointTest, ACellIsEvaluatedFromTheCheckpointItsValidationChose) {
  const fs::path dir = TempDir("experiment-best", /*create=*/true), out = dir / "out";
  const fs::path suite = dir / "suite.textproto";
  std::ofstream(suite) << R"(name: "best"
scenario {
  name: "m5"
  config {
    env { num_processes: 5 terminal_cost: [0, 1, 2] messages: LAST_ACTION declaration: LEARNED agent { } agent { } }
    ppo { batch_steps: 4000 warm_start_steps: 40000 warm_start_epochs: 5 critic_warmup_updates: 2 }
    runtime { checkpoint_every: 2 validation_episodes: 500 }
  }
  variant { name: "v" warm_start_kind: "fusion" }
}
sampling_cost: 0.01
seeds: 1
agent_steps: 40000
workers: 0
eval_episodes: 1000
eval_greedy: true
eval_best_checkpoint: true
classical: ["fusion"]
classical_p: [0.9]
)";
  ChildProcess run = ChildProcess::Spawn(
      {std::string(MARLA_BIN_DIR) + "/marla", "experiment", "--suite", suite.string(), "--out", out.string()},
      (dir / "run.log").string());
  ASSERT_TRUE(run.WaitFor(seconds(240))) << Read(dir / "run.log");
  ASSERT_TRUE(ExitedCleanly(*run.status())) << Read(dir / "run.log");
  const std::vector<fs::path> results = Results(out);
  ASSERT_EQ(results.size(), 1u) << Read(dir / "run.log");
  std::ifstream in(results[0]);
  const nlohmann::json cell = nlohmann::json::parse(in);
  const std::string run_dir = cell.value("run_dir", "");
  EXPECT_EQ(cell["eval"].value("policy", ""), "checkpoint:" + run_dir + "/best.ckpt") << cell.dump();

  // best.ckpt is the last checkpoint validation.csv marks best, at its risk there.
  std::ifstream csv(out / run_dir / "validation.csv");
  std::string line;
  std::getline(csv, line);
  ASSERT_EQ(line, "update,agent_steps,wall_seconds,bayes_risk,bayes_risk_ci95,error_rate,avg_samples,best");
  int rows = 0;
  uint64_t best_update = 0;
  double best_risk = -1;
  while (std::getline(csv, line)) {
    std::vector<std::string> f;
    std::stringstream fields(line);
    for (std::string v; std::getline(fields, v, ',');) f.push_back(v);
    ASSERT_EQ(f.size(), 8u) << line;
    ++rows;
    if (f[7] == "1") {
      best_update = std::stoull(f[0]);
      best_risk = std::stod(f[3]);
    }
  }
  EXPECT_GE(rows, 4) << "a validation every 2 of about 10 updates";
  EXPECT_EQ(cell.value("best_checkpoint_updates", 0u), best_update) << cell.dump();
  EXPECT_NEAR(cell.value("best_checkpoint_validation_bayes_risk", -1.0), best_risk, 1e-5) << cell.dump();
  EXPECT_LE(best_update, cell.value("updates", 0u)) << cell.dump();

  const fs::path eval_json = dir / "eval.json";
  ChildProcess eval = ChildProcess::Spawn({std::string(MARLA_BIN_DIR) + "/marla", "eval", "--config",
                                           ((out / run_dir).parent_path() / "config.textproto").string(), "--policy",
                                           "checkpoint:" + (out / run_dir / "best.ckpt").string(), "--episodes", "1000",
                                           "--seed", "777", "--greedy", "--json", eval_json.string()},
                                          (dir / "eval.log").string());
  ASSERT_TRUE(eval.WaitFor(seconds(60))) << Read(dir / "eval.log");
  ASSERT_TRUE(ExitedCleanly(*eval.status())) << Read(dir / "eval.log");
  std::ifstream eval_in(eval_json);
  EXPECT_EQ(nlohmann::json::parse(eval_in).value("bayes_risk", -2.0), cell["eval"].value("bayes_risk", -1.0));
  std::ifstream summary_in(out / "results.json");
  EXPECT_TRUE(nlohmann::json::parse(summary_in).value("eval_best_checkpoint", false));
  fs::remove_all(dir);
}

TEST(RenderTest, AnEpisodeIsWrittenStepByStepAndTheSameSeedGivesTheSameEpisode) {
  const fs::path dir = TempDir("render", /*create=*/true);
  auto render = [&](const std::string& out) {
    ChildProcess child =
        ChildProcess::Spawn({std::string(MARLA_BIN_DIR) + "/marla", "render", "--config",
                             std::string(MARLA_SOURCE_DIR) + "/deploy/configs/independent.textproto", "--policy",
                             "fusion:0.9", "--seed", "3", "--episode", "5", "--out", (dir / out).string(), "--no-draw"},
                            (dir / (out + ".log")).string());
    EXPECT_TRUE(child.WaitFor(seconds(30)));
    EXPECT_TRUE(ExitedCleanly(child.status().value_or(-1))) << Read(dir / (out + ".log"));
  };
  render("a");
  render("b");
  const std::string csv = Read(dir / "a" / "episode.csv");
  EXPECT_EQ(csv, Read(dir / "b" / "episode.csv"));
  std::ifstream in(dir / "a" / "episode.json");
  const nlohmann::json meta = nlohmann::json::parse(in);
  const int m = meta["num_processes"], k = meta["num_agents"];
  ASSERT_EQ(k, 2);
  std::vector<int> sampled(k, 0), stops(k, 0);
  std::istringstream lines(csv);
  std::string line;
  std::getline(lines, line);  // header
  int rows = 0;
  while (std::getline(lines, line)) {
    std::vector<double> f;
    std::stringstream ss(line);
    for (std::string cell; std::getline(ss, cell, ',');) f.push_back(std::stod(cell));
    ASSERT_EQ(f.size(), static_cast<size_t>(7 + m)) << line;
    const int agent = static_cast<int>(f[1]), action = static_cast<int>(f[3]), process = static_cast<int>(f[4]);
    if (action >= 0 && action < m) ++sampled[agent];
    if (action >= m) ++stops[agent];
    // LAST_ACTION: a sample's message is the process sampled.
    if (process >= 0) {
      EXPECT_EQ(static_cast<int>(f[6]), process) << line;
    }
    double sum = 0;
    for (int i = 0; i < m; ++i) sum += f[7 + i];
    EXPECT_NEAR(sum, 1.0, 1e-6) << line;
    ++rows;
  }
  EXPECT_GT(rows, 2 * k);
  for (int a = 0; a < k; ++a) {
    EXPECT_EQ(sampled[a], meta["samples"][a].get<int>()) << "agent " << a;
    EXPECT_EQ(stops[a], 1) << "agent " << a;
  }
  EXPECT_GE(meta.value("anomaly", -1), 0);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace marla
