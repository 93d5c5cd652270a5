#include "cli/experiment_command.h"

namespace marla {

CLI::App* AddExperimentCommand(CLI::App& app, ExperimentOptions& o) {
  CLI::App* cmd = app.add_subcommand(
      "experiment",
      "Train and evaluate every cell of a suite (scenarios x variants x sampling costs x seeds, e.g. "
      "deploy/experiments/paper-independent.textproto) with the learner and local workers, evaluate the "
      "classical policies on the same held-out episodes, and write results.json, results.md and figures/ "
      "to the output directory. Rerunning the same command skips finished cells and resumes an "
      "interrupted one; Ctrl-C stops cleanly.");
  cmd->add_option("--suite", o.suite_path, "Suite file (protobuf text format, proto/marla/suite.proto)")
      ->required()
      ->check(CLI::ExistingFile);
  cmd->add_option("--out", o.out_dir, "Output directory (created; reuse it to resume)")->required();
  cmd->add_option("--only-variant", o.only_variants,
                  "Run only this variant (repeatable; e.g. marla-last-action): the suite's cells of it, with their "
                  "configs, seeds and budgets; scenarios without it are left out");
  cmd->add_option("--only-cost", o.only_costs, "Run only this sampling cost of the suite's (repeatable)");
  cmd->add_flag("!--no-report", o.report, "Skip results.md and the figures (reports/report.py)");
  cmd->add_option("--cell", o.cell,
                  "Run only the cell of this index (what --list-cells prints; a Slurm array task, "
                  "deploy/slurm/submit_suite.sh): no results.json or report, which a run without --cell writes")
      ->check(CLI::NonNegativeNumber);
  cmd->add_flag("--list-cells", o.list_cells, "Print each cell's index and label and exit (claims --out)");
  cmd->add_option("--report-script", o.report_script,
                  "The report script (default: share/marla/report.py beside the directory of this executable, "
                  "where the build and the install put it)");
  return cmd;
}

}  // namespace marla
