#!/usr/bin/env bash
# One cell of a `marla experiment` suite as one task of a Slurm job array: the cell of index
# $SLURM_ARRAY_TASK_ID (marla experiment --list-cells), trained and evaluated on this task's
# node with the suite's local workers. deploy/slurm/submit_suite.sh submits the array and the
# report job that runs after it; by hand:
#
#   sbatch --array=0-N --cpus-per-task=C deploy/slurm/suite.sbatch SUITE OUT
#
# OUT must be on a file system every node sees. A task that is killed leaves its cell
# resumable: rerunning the task (or the whole suite) continues it from its last checkpoint.
# Environment (optional): MARLA_BIN (default $SLURM_SUBMIT_DIR/build/bin).
#SBATCH --job-name=marla-cell
#SBATCH --output=marla-cell-%A_%a.out
set -euo pipefail
SUITE=${1:?usage: sbatch --array=0-N deploy/slurm/suite.sbatch SUITE OUT}
OUT=${2:?usage: sbatch --array=0-N deploy/slurm/suite.sbatch SUITE OUT}
BIN=${MARLA_BIN:-${SLURM_SUBMIT_DIR:-.}/build/bin}
CELL=${SLURM_ARRAY_TASK_ID:?suite.sbatch runs as a job array task (sbatch --array=...)}
exec "$BIN/marla" experiment --suite "$SUITE" --out "$OUT" --cell "$CELL"
