#!/usr/bin/env bash
# Learning quality under worker churn (learning under chaos): for each seed,
# `marla train --workers 2` on M = 5 (deploy/configs/independent-m5-learning.textproto) once
# without faults and once with a worker SIGKILLed every KILL_EVERY seconds (marla train
# restarts it), both to the same agent-step budget; then the final policies are evaluated on the
# same 20,000 held-out episodes. Quality = Bayes risk without faults / with churn (1 = equal,
# > 1 = churn did better). Prints a markdown table (README "Faults").
# Usage: deploy/churn_quality.sh [STEPS] [SEEDS] [KILL_EVERY]   (default 3000000 3 10)
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS=${1:-3000000}
SEEDS=${2:-3}
KILL_EVERY=${3:-10}
MARLA=build/bin/marla
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT

risk() { python3 -c 'import json,sys; j=json.load(open(sys.argv[1])); print("%.4f %.4f" % (j["bayes_risk"], j["bayes_risk_ci95"]))' "$1"; }

echo "| seed | Bayes risk, no faults | Bayes risk, churn | worker kills | quality (no faults / churn) |"
echo "|---|---|---|---|---|"
for seed in $(seq 1 "$SEEDS"); do
  sed "s/^seed: .*/seed: $seed/" deploy/configs/independent-m5-learning.textproto > "$OUT/c$seed.textproto"
  for run in calm churn; do
    dir="$OUT/$run$seed"
    "$MARLA" train --config "$OUT/c$seed.textproto" --workers 2 --steps "$STEPS" --eval-episodes 0 \
      --run-dir "$dir" > "$OUT/$run$seed.log" 2>&1 &
    train=$!
    kills=0
    if [ "$run" = churn ]; then
      while kill -0 "$train" 2>/dev/null; do
        sleep "$KILL_EVERY"
        [ -f "$dir/endpoint" ] || continue
        ep=$(cat "$dir/endpoint")
        victim=$(pgrep -f -- "marla-worker --learner $ep --id worker-$((RANDOM % 2))" | head -n 1 || true)
        if [ -n "$victim" ] && kill -KILL "$victim" 2>/dev/null; then kills=$((kills + 1)); fi
      done
    fi
    wait "$train"
    echo "$kills" > "$OUT/$run$seed.kills"
    "$MARLA" eval --config "$OUT/c$seed.textproto" --policy "checkpoint:$dir" --episodes 20000 --seed 777 \
      --json "$OUT/$run$seed.json" > /dev/null
  done
  read -r calm calm_ci < <(risk "$OUT/calm$seed.json")
  read -r churn churn_ci < <(risk "$OUT/churn$seed.json")
  echo "| $seed | $calm ± $calm_ci | $churn ± $churn_ci | $(cat "$OUT/churn$seed.kills") | $(python3 -c "print('%.3f' % ($calm / $churn))") |"
done
