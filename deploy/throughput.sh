#!/usr/bin/env bash
# End-to-end training throughput on this machine: the in-process loop against marla-learner
# with 1 and 2 local workers, default scenario (M = 10), STEPS agent-steps each, and the wall
# time until a warm-started 2-worker run's batches (5-update moving average) beat the best
# threshold team. Prints markdown tables (README "Distributed training").
# Usage: deploy/throughput.sh [STEPS]   (default 1000000)
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS=${1:-1000000}
MARLA=build/bin/marla
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT

echo "| loop | agent-steps | wall (training) | agent-steps/s |"
echo "|---|---|---|---|"
for w in 0 1 2; do
  "$MARLA" train --config deploy/configs/independent.textproto --workers "$w" --steps "$STEPS" \
    --eval-episodes 0 --run-dir "$OUT/w$w" > "$OUT/w$w.log" 2>&1
  label=$([ "$w" = 0 ] && echo "in process" || echo "learner + $w worker(s)")
  tail -n 1 "$OUT/w$w/metrics.csv" | awk -F, -v l="$label" '{printf "| %s | %d | %.1f s | %.0f |\n", l, $2, $4, $2 / $4}'
done

# Time to the best threshold team's Bayes risk (1.2020 on 50,000 held-out episodes, c = 0.01).
"$MARLA" train --config deploy/configs/m10-warm-last-action.textproto --workers 2 --steps "$STEPS" \
  --eval-episodes 0 --run-dir "$OUT/warm" > "$OUT/warm.log" 2>&1
echo
awk -F, 'NR > 1 { r[NR] = $5; s = 0; n = 0; for (i = NR; i > 1 && i > NR - 5; --i) { s += r[i]; ++n }
  if (n == 5 && s / n < 1.2020 && !done) { printf "warm-started (fusion:0.9), 2 workers: batches beat threshold:0.8 (1.2020) from update %d, %d agent-steps, %.1f s\n", $1, $2, $4; done = 1 } }
  END { if (!done) print "warm-started run: never below 1.2020" }' "$OUT/warm/metrics.csv"
grep -o "warm start: imitated .* in [0-9.]* s" "$OUT/warm.log" | sed 's/^/before that, /' || true
