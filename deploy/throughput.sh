#!/usr/bin/env bash
# End-to-end training throughput on this machine: the in-process loop against marla-learner
# with 1 and 2 local workers, STEPS agent-steps each, from scratch with the default PPO settings,
# and the training time until the 2-worker run's batches (5-update moving average) beat the
# best threshold team. Prints markdown tables (README "Distributed training").
# Usage: deploy/throughput.sh [STEPS [CONFIG [THRESHOLD_RISK]]]
#   defaults: 1000000, deploy/configs/independent-argmax.textproto (M = 10, c = 0.01), 1.2044
#   (threshold:0.8 on 10,000 held-out episodes, the table `marla train` prints for that config).
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS=${1:-1000000}
CONFIG=${2:-deploy/configs/independent-argmax.textproto}
BEST=${3:-1.2044}
MARLA=build/bin/marla
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT

echo "| loop | agent-steps | wall (training) | agent-steps/s |"
echo "|---|---|---|---|"
for w in 0 1 2; do
  "$MARLA" train --config "$CONFIG" --workers "$w" --steps "$STEPS" \
    --eval-episodes 0 --run-dir "$OUT/w$w" > "$OUT/w$w.log" 2>&1
  label=$([ "$w" = 0 ] && echo "in process" || echo "learner + $w worker(s)")
  tail -n 1 "$OUT/w$w/metrics.csv" | awk -F, -v l="$label" '{printf "| %s | %d | %.1f s | %.0f |\n", l, $2, $4, $2 / $4}'
done

echo
awk -F, -v best="$BEST" 'NR > 1 { r[NR] = $5; s = 0; n = 0; for (i = NR; i > 1 && i > NR - 5; --i) { s += r[i]; ++n }
  if (n == 5 && s / n < best && !done) { printf "2 workers, from scratch: batches beat the best threshold team (%s) from update %d, %d agent-steps, %.1f s of training\n", best, $1, $2, $4; done = 1 } }
  END { if (!done) printf "2 workers, from scratch: never below %s in %d agent-steps\n", best, $2 }' "$OUT/w2/metrics.csv"
