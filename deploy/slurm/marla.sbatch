#!/usr/bin/env bash
# MARLA on a Slurm allocation: the learner on the first node, workers on every task that is
# left (all allocated nodes), each told the learner's address.
#
#   sbatch --nodes=4 --ntasks-per-node=2 deploy/slurm/marla.sbatch CONFIG [RUN_DIR]
#
# Environment (optional): MARLA_BIN (default $SLURM_SUBMIT_DIR/build/bin), MARLA_PORT (5555),
# MARLA_STEPS (agent-steps, default the config's), MARLA_LEARNER_RANKS (1; R > 1: the first R
# tasks are data-parallel learner ranks, rank 0 on the first node, meeting at its port
# MARLA_PORT + 1; the workers are the tasks left; MARLA_RANK_INTERFACE: the network interface the
# ranks' gradients travel on, where the nodes' names resolve to another network), MARLA_KEYS: a directory with learner.secret,
# learner.public, worker.secret and allow/ (the admitted *.public): then every connection is
# CURVE-encrypted and authenticated. Without MARLA_KEYS the learner listens unauthenticated on
# all interfaces (--insecure-bind-all): only on a trusted cluster network.
# RUN_DIR must be on a file system every node sees (the learner writes RUN_DIR/endpoint there).
#SBATCH --job-name=marla
#SBATCH --output=marla-%j.out
set -euo pipefail

CONFIG=${1:?usage: sbatch deploy/slurm/marla.sbatch CONFIG [RUN_DIR]}
RUN_DIR=${2:-runs/slurm-${SLURM_JOB_ID}}
BIN=${MARLA_BIN:-${SLURM_SUBMIT_DIR:-.}/build/bin}
PORT=${MARLA_PORT:-5555}
LEARNER_HOST=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)
RANKS=${MARLA_LEARNER_RANKS:-1}
WORKERS=$((SLURM_NTASKS - RANKS))
if [ "$WORKERS" -lt 1 ]; then echo "marla.sbatch: need at least $((RANKS + 1)) tasks ($RANKS learner ranks + workers)" >&2; exit 2; fi

learner_args=(--config "$CONFIG" --run-dir "$RUN_DIR" --bind "tcp://*:$PORT")
worker_args=()
if [ -n "${MARLA_KEYS:-}" ]; then
  learner_args+=(--curve-secret "$MARLA_KEYS/learner.secret" --allow "$MARLA_KEYS/allow")
  worker_args+=(--curve-secret "$MARLA_KEYS/worker.secret" --server-public "$MARLA_KEYS/learner.public")
else
  learner_args+=(--insecure-bind-all)
fi
if [ -n "${MARLA_STEPS:-}" ]; then learner_args+=(--steps "$MARLA_STEPS"); fi
rank_args=()
if [ "$RANKS" -gt 1 ]; then
  rank_args=(--ranks "$RANKS" --rendezvous "tcp:$LEARNER_HOST:$((PORT + 1))")
  if [ -n "${MARLA_RANK_INTERFACE:-}" ]; then rank_args+=(--rank-interface "$MARLA_RANK_INTERFACE"); fi
  learner_args+=("${rank_args[@]}" --rank 0)
fi

mkdir -p "$RUN_DIR"
rm -f "$RUN_DIR/endpoint"
echo "marla.sbatch: job $SLURM_JOB_ID, learner on $LEARNER_HOST:$PORT, $WORKERS workers, run dir $RUN_DIR"
srun --overlap --nodes=1 --ntasks=1 -w "$LEARNER_HOST" "$BIN/marla-learner" "${learner_args[@]}" &
learner=$!
if [ "$RANKS" -gt 1 ]; then  # ranks 1 .. R-1: they end when rank 0 does
  srun --overlap --ntasks=$((RANKS - 1)) bash -c 'exec "$0" "${@:1}" --rank $((SLURM_PROCID + 1))' \
    "$BIN/marla-learner" "${rank_args[@]}" &
fi
for _ in $(seq 600); do  # up to 60 s for the learner to listen
  [ -f "$RUN_DIR/endpoint" ] && break
  kill -0 "$learner" 2>/dev/null || { wait "$learner"; exit $?; }
  sleep 0.1
done
[ -f "$RUN_DIR/endpoint" ] || { echo "marla.sbatch: the learner did not start listening" >&2; kill "$learner"; exit 1; }
srun --overlap --ntasks="$WORKERS" bash -c 'exec "$0" --learner "$1" --id "$(hostname -s)-$SLURM_PROCID" "${@:2}"' \
  "$BIN/marla-worker" "tcp://$LEARNER_HOST:$PORT" "${worker_args[@]}" &
workers=$!
status=0
wait "$learner" || status=$?
wait "$workers" || true  # they exit when the learner says the run is over
echo "marla.sbatch: learner exited with status $status"
exit "$status"
