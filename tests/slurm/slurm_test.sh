#!/usr/bin/env bash
# The Slurm recipe for real: a single-node Slurm cluster from Debian's slurm-wlm and munge
# (munged, slurmctld, slurmd; state and spool in a temp dir), then
#   sbatch --wait --ntasks=3 deploy/slurm/marla.sbatch CONFIG RUN_DIR
# with CURVE keys: a learner and two workers as tasks. Checks that training progressed, both
# workers contributed and the job ended cleanly; again with two data-parallel learner ranks
# (MARLA_LEARNER_RANKS=2, four tasks). Then the smoke suite as a job array
# (deploy/slurm/submit_suite.sh): every cell done by its own task, the report job after them.
# Stops the daemons by their pids.
# Exit 77 (ctest: skipped) with a message where Slurm is not installed or cannot start.
# Usage: slurm_test.sh SOURCE_DIR BIN_DIR
set -uo pipefail
SRC=$1
BIN=$2
skip() { echo "SKIPPED: $*"; exit 77; }
for tool in munged slurmctld slurmd sbatch sinfo scontrol; do
  command -v "$tool" >/dev/null || skip "$tool not installed (Debian packages slurm-wlm and munge)"
done
[ "$(id -u)" = 0 ] || skip "the single-node cluster runs its daemons as root"

D=$(mktemp -d /tmp/marla-slurm.XXXXXX)
cleanup() {
  for f in slurmd slurmctld munged; do
    [ -f "$D/$f.pid" ] && kill "$(cat "$D/$f.pid")" 2>/dev/null
  done
  sleep 0.5
  rm -rf "$D"
}
trap cleanup EXIT
mkdir -p "$D/state" "$D/spool" "$D/keys/allow"
H=$(hostname -s)
head -c 1024 /dev/urandom > "$D/munge.key"
chmod 600 "$D/munge.key"
munged -f --key-file="$D/munge.key" --socket="$D/munge.sock" --pid-file="$D/munged.pid" \
  --log-file="$D/munged.log" --seed-file="$D/munged.seed" || skip "munged does not start here"
# PORT to PORT + 5 (Slurm, the learners and their rendezvous), below the kernel's ephemeral
# range (ip_local_port_range, 32768 up by default), where the other tests' sockets are bound.
PORT=$((20000 + RANDOM % 12000))
cat > "$D/slurm.conf" <<CONF
ClusterName=marlatest
SlurmctldHost=$H
SlurmUser=root
SlurmdUser=root
SlurmctldPort=$PORT
SlurmdPort=$((PORT + 1))
AuthType=auth/munge
AuthInfo=socket=$D/munge.sock
CredType=cred/munge
StateSaveLocation=$D/state
SlurmdSpoolDir=$D/spool
SlurmctldPidFile=$D/slurmctld.pid
SlurmdPidFile=$D/slurmd.pid
SlurmctldLogFile=$D/slurmctld.log
SlurmdLogFile=$D/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SlurmdParameters=config_overrides
MpiDefault=none
ReturnToService=2
NodeName=$H CPUs=8 State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF=$D/slurm.conf
slurmctld -f "$SLURM_CONF" || skip "slurmctld does not start here"
slurmd -f "$SLURM_CONF" || skip "slurmd does not start here"
for _ in $(seq 100); do
  sinfo -h -o %t 2>/dev/null | grep -q idle && break
  sleep 0.2
done
sinfo -h -o %t 2>/dev/null | grep -q idle || skip "the Slurm node did not come up: $(tail -n 3 "$D/slurmd.log")"

"$BIN/marla" keygen "$D/keys/learner" >/dev/null && "$BIN/marla" keygen "$D/keys/worker" >/dev/null || exit 1
cp "$D/keys/worker.public" "$D/keys/allow/"
RUN="$D/run"
cd "$SRC"
MARLA_BIN="$BIN" MARLA_KEYS="$D/keys" MARLA_STEPS=60000 MARLA_PORT=$((PORT + 2)) \
  timeout 240 sbatch --wait --ntasks=3 --output="$D/job.out" deploy/slurm/marla.sbatch \
  deploy/configs/independent-m5-learning.textproto "$RUN"
status=$?
fail() { echo "FAILED: $*"; echo "--- job output"; tail -n 30 "$D/job.out"; exit 1; }
[ "$status" = 0 ] || fail "sbatch --wait returned $status"
rows=$(($(wc -l < "$RUN/metrics.csv") - 1))
[ "$rows" -ge 5 ] || fail "only $rows updates in metrics.csv"
contributors=$(grep -cE '^   "accepted_steps": [1-9]' "$RUN/ingest.json")  # worker entries (top level is indented 1)
[ "$contributors" = 2 ] || fail "$contributors workers contributed (want 2): $(cat "$RUN/ingest.json")"
grep -q '"curve": true' "$RUN/ingest.json" || fail "the job ran without CURVE"
[ -f "$RUN/final.ckpt" ] || fail "no final checkpoint"
trained="$rows updates, $(tail -n 1 "$RUN/metrics.csv" | cut -d, -f2) agent-steps"

# Two data-parallel learner ranks as tasks (MARLA_LEARNER_RANKS), then two workers.
RUN2="$D/run-ranks"
MARLA_BIN="$BIN" MARLA_KEYS="$D/keys" MARLA_STEPS=40000 MARLA_PORT=$((PORT + 4)) MARLA_LEARNER_RANKS=2 \
  timeout 240 sbatch --wait --ntasks=4 --output="$D/job-ranks.out" deploy/slurm/marla.sbatch \
  deploy/configs/independent-m5-learning.textproto "$RUN2"
status=$?
[ "$status" = 0 ] || { cp "$D/job-ranks.out" "$D/job.out"; fail "sbatch --wait (2 learner ranks) returned $status"; }
[ -f "$RUN2/final.ckpt" ] || { cp "$D/job-ranks.out" "$D/job.out"; fail "no final checkpoint with 2 learner ranks"; }
grep -q "learner rank 1 of 2: .* updates; rank 0 ended the run" "$D/job-ranks.out" ||
  { cp "$D/job-ranks.out" "$D/job.out"; fail "learner rank 1 did not train to the end of the run"; }
ranked="$(($(wc -l < "$RUN2/metrics.csv") - 1)) updates with 2 learner ranks"

# A suite as a job array (deploy/slurm/submit_suite.sh): one task per cell of the smoke suite,
# then the report job, which starts only when every cell task succeeded.
OUT="$D/suite"
submitted=$(MARLA_BIN="$BIN" deploy/slurm/submit_suite.sh deploy/experiments/smoke.textproto "$OUT" \
  --cpus-per-task=1) || fail "submit_suite.sh failed: $submitted"
report_job=$(echo "$submitted" | awk '/^report/ {print $2}')
cells=$("$BIN/marla" experiment --suite deploy/experiments/smoke.textproto --out "$OUT" --list-cells | wc -l)
job_state() { scontrol show job "$1" 2>/dev/null | grep -o 'JobState=[A-Z_]*' | cut -d= -f2; }
state=""
for _ in $(seq 1200); do  # at most 240 s
  state=$(job_state "$report_job")
  case "$state" in COMPLETED|FAILED|CANCELLED|TIMEOUT|NODE_FAIL|OUT_OF_MEMORY) break ;; esac
  sleep 0.2
done
suite_fail() {
  echo "FAILED: $*"
  for f in "$OUT"/slurm-*.out; do echo "--- $f"; tail -n 15 "$f"; done
  exit 1
}
[ "$state" = COMPLETED ] || suite_fail "the report job ended as '$state'"
done_cells=$(find "$OUT/cells" -name result.json | wc -l)
[ "$done_cells" = "$cells" ] || suite_fail "$done_cells of $cells cells have a result"
grep -q '"complete": true' "$OUT/results.json" || suite_fail "results.json is not complete"
[ -s "$OUT/results.md" ] || suite_fail "no results.md"
for i in $(seq 0 $((cells - 1))); do
  grep -q "Bayes risk" "$OUT/slurm-cell-$i.out" || suite_fail "cell task $i did not train its cell"
done
echo "PASSED: Slurm job with a learner and 2 workers (CURVE): $trained; $ranked; the smoke suite as an array of $cells cell tasks and a report job"
