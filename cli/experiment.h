// RunExperiment: `marla experiment`. Trains and evaluates every cell of a suite
// (proto/marla/suite.proto: scenario × variant × sampling cost × seed) with the learner and
// local workers, evaluates the classical policies of every scenario and cost on the same
// held-out episodes, and writes what the figures and docs are made from:
//
//   OUT/suite.textproto                       the suite as run
//   OUT/classical/<scenario>/c<cost>.json     classical kinds × P, evaluated
//   OUT/cells/<scenario>/<variant>/c<cost>/seed<n>/{config.textproto, run/, result.json}
//   OUT/results.json                          everything above in one file, plus the machine
//
// Resumable: a cell with a result.json is skipped; a cell whose run has a checkpoint but no
// result resumes its training. Then report.py (reports/, found by FindScript in
// cli/find_script.h) makes OUT/results.md, OUT/figures/ (PNG and SVG) and OUT/curves.json (the
// cells' training curves) when python3 with matplotlib is there; a missing script is refused
// before anything runs. deploy/experiments/publish.sh copies the files that regenerate the
// report, without the per-cell directories, e.g. to docs/results/.
#ifndef MARLA_CLI_EXPERIMENT_H_
#define MARLA_CLI_EXPERIMENT_H_

#include <atomic>
#include <string>
#include <vector>

#include "marla/suite.pb.h"

namespace marla {

// Reads and validates a suite; throws ConfigError naming the field and the value.
ExperimentSuite LoadExperimentSuite(const std::string& path);

// The part of `suite` with only the named variants (in every scenario that has one; scenarios
// left without a variant are dropped) and only the named sampling costs; an empty list keeps
// all. Cells keep their configs, seeds and budgets, so a selection reruns some cells of a suite
// exactly as the whole suite trains them. Throws ConfigError naming a variant no scenario has,
// or a cost the suite does not list.
ExperimentSuite SelectCells(const ExperimentSuite& suite, const std::vector<std::string>& variants,
                            const std::vector<double>& sampling_costs);

struct ExperimentOptions {
  std::string suite_path, out_dir;
  bool report = true;         // run the report script at the end
  std::string report_script;  // its path; empty: FindScript's default (next to the executable)
  // SelectCells: run only these variants and costs (empty: all). The output directory records
  // the selected suite, so it cannot be mixed with the whole suite's.
  std::vector<std::string> only_variants;
  std::vector<double> only_costs;
  // A Slurm array task (deploy/slurm/suite.sbatch): >= 0 runs only the cell of this index in
  // ExpandCells' order (what --list-cells prints) and writes no results.json and no report;
  // a run without it afterwards finds every cell done and writes them.
  int cell = -1;
  bool list_cells = false;  // claim the output directory, print "index<TAB>label" per cell, run nothing
  const std::atomic<bool>* stop = nullptr;
};

// Returns the process exit code: 0 when every cell (or the one of `cell`) is done, 130 when
// stopped (rerun to resume),
// 1 when a cell or the report failed, 2 for a bad suite, output directory or report script.
int RunExperiment(const ExperimentOptions& options);

}  // namespace marla

#endif  // MARLA_CLI_EXPERIMENT_H_
