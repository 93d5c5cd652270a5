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
// result resumes its training. Then deploy/experiments/report.py makes OUT/results.md and
// OUT/figures/ (PNG and SVG) when python3 with matplotlib is there.
#ifndef MARLA_CLI_EXPERIMENT_H_
#define MARLA_CLI_EXPERIMENT_H_

#include <atomic>
#include <string>
#include <vector>

#include "marla/suite.pb.h"

namespace marla {

// Reads and validates a suite; throws ConfigError naming the field and the value.
ExperimentSuite LoadExperimentSuite(const std::string& path);

struct ExperimentOptions {
  std::string suite_path, out_dir;
  bool report = true;  // run the report script at the end
  const std::atomic<bool>* stop = nullptr;
};

// Returns the process exit code: 0 when every cell is done, 130 when stopped (rerun to resume),
// 1 when a cell failed, 2 for a bad suite.
int RunExperiment(const ExperimentOptions& options);

}  // namespace marla

#endif  // MARLA_CLI_EXPERIMENT_H_
