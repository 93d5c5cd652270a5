#!/usr/bin/env bash
# A `marla experiment` suite on a Slurm cluster, in one command: one array task per cell
# (deploy/slurm/suite.sbatch), then a report job that starts when every task has succeeded
# (afterok) and writes results.json, results.md and figures/ as `marla experiment` does.
#
#   deploy/slurm/submit_suite.sh SUITE OUT [sbatch options for the cell tasks...]
#   e.g. deploy/slurm/submit_suite.sh deploy/experiments/paper-quick.textproto runs/paper-quick --cpus-per-task=3
#
# Prints the two job ids ("cells JOB" and "report JOB"). OUT must be on a file system every
# node sees. Resubmitting the same command after a failure reruns only the unfinished cells'
# work (finished cells are kept). Environment (optional): MARLA_BIN (default ./build/bin).
set -euo pipefail
SUITE=${1:?usage: submit_suite.sh SUITE OUT [sbatch options]}
OUT=${2:?usage: submit_suite.sh SUITE OUT [sbatch options]}
shift 2
HERE=$(cd "$(dirname "$0")" && pwd)
BIN=${MARLA_BIN:-$(pwd)/build/bin}
export MARLA_BIN=$BIN
# Claims OUT for this suite (a directory of another suite is refused here) and counts the cells.
CELLS=$("$BIN/marla" experiment --suite "$SUITE" --out "$OUT" --list-cells | wc -l)
if [ "$CELLS" -lt 1 ]; then echo "submit_suite.sh: $SUITE has no cells" >&2; exit 2; fi
cells_job=$(sbatch --parsable --array="0-$((CELLS - 1))" --output="$OUT/slurm-cell-%a.out" "$@" \
  "$HERE/suite.sbatch" "$SUITE" "$OUT")
report_job=$(sbatch --parsable --dependency="afterok:$cells_job" --output="$OUT/slurm-report.out" \
  --job-name=marla-report --wrap="\"$BIN/marla\" experiment --suite \"$SUITE\" --out \"$OUT\"")
echo "cells $cells_job ($CELLS tasks)"
echo "report $report_job"
