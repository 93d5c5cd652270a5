// The cells of a `marla experiment` suite (cli/experiment.h) and what they are compared with:
// each cell's config, the classical grid of every scenario and cost, and training and
// evaluating one cell. Every result is a file under the output directory, written atomically,
// so each function here reads what an earlier run finished instead of redoing it.
#ifndef MARLA_CLI_EXPERIMENT_CELLS_H_
#define MARLA_CLI_EXPERIMENT_CELLS_H_

#include <atomic>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "env/env_spec.h"
#include "marla/suite.pb.h"

namespace marla {

// "0.01" → "c0.01": a directory name for a cost that reads back as the same number.
std::string CostTag(double cost);

struct CellKey {
  const SuiteScenario* scenario;
  const SuiteVariant* variant;
  double cost;
  int seed;
  std::filesystem::path dir;  // OUT/cells/<scenario>/<variant>/c<cost>/seed<n>
  std::string Label() const;  // "scenario / variant / c=0.01 / seed 2", for progress and errors
};

// The scenario's own spec at `cost`: what its classical grid is evaluated on. `source` names it
// in a ConfigError (the scenario's name if empty).
EnvSpec ScenarioSpec(const SuiteScenario& scenario, double cost, const std::string& source = "");

// The config a cell trains with: the scenario's, at the cell's cost and seed, changed as the
// variant says. The warm start's P is filled in by RunCell (it depends on evaluations).
ExperimentConfig CellConfig(const CellKey& cell);

// Every cell of the suite under `out`, in the order they run: scenario, variant, cost, seed.
std::vector<CellKey> ExpandCells(const ExperimentSuite& suite, const std::filesystem::path& out);

// The classical kinds × P of every scenario and cost on the evaluation episodes, from
// OUT/classical/<scenario>/c<cost>.json or evaluated and written there:
// {scenario: {"c<cost>": {kind: [summary...]}}}.
nlohmann::json ClassicalGrid(const ExperimentSuite& suite, const std::filesystem::path& out);

struct CellOutcome {
  enum Status { kDone, kStopped, kFailed } status = kStopped;
  nlohmann::json result;          // kDone: what the cell's result.json holds
  bool from_earlier_run = false;  // kDone: result.json was there already
  double train_seconds = 0;       // kDone and trained now: the training's wall time
};

// The cell's result.json if it is there; else trains the cell (resuming a run directory with a
// checkpoint), evaluates its final checkpoint on the suite's episodes, pairs it there with the
// best decentralized rule of its scenario's grid ("paired_with_best_rule": the team minus the
// rule, episode by episode; null for a variant that keeps fewer agents) and writes result.json.
// The rule's episodes are played once per scenario and cost and kept beside the grid's file
// (OUT/classical/<scenario>/c<cost>.best-rule.json) for the cells that follow.
// kStopped when *stop is set before or during training (rerun to resume); kFailed, reported
// on stderr, when the local cluster fails. `progress` ("[3/6]") starts the line it prints.
CellOutcome RunCell(const CellKey& cell, const ExperimentSuite& suite, const std::filesystem::path& out,
                    const std::atomic<bool>* stop, const std::string& progress);

}  // namespace marla

#endif  // MARLA_CLI_EXPERIMENT_CELLS_H_
