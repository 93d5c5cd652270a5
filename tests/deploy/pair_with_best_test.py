#!/usr/bin/python3
"""deploy/experiments/pair_with_best.py on a tiny suite: each cell is paired with the lowest-risk
decentralized rule of its cost (never pooled, which is lower still), the paired difference is the
cell's risk minus the rule's on the same fresh episodes, a rerun reuses the evaluations, and
pairing on the suite's own episodes is refused.
Usage: pair_with_best_test.py SOURCE_DIR BIN_DIR"""
import json
import pathlib
import subprocess
import sys
import tempfile

src, bin_dir = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
script = src / "deploy/experiments/pair_with_best.py"
marla = str(bin_dir / "marla")
errors = []
with tempfile.TemporaryDirectory(prefix="marla-pair-with-best-") as tmp:
    tmp = pathlib.Path(tmp)
    suite = tmp / "tiny.textproto"
    suite.write_text(
        'name: "tiny"\n'
        'scenario { name: "m3" config { env { num_processes: 3 messages: LAST_ACTION declaration: LEARNED '
        "agent { } agent { } } ppo { batch_steps: 500 minibatch: 128 epochs: 2 rollout_envs: 8 "
        'warm_start_steps: 4000 warm_start_epochs: 2 critic_warmup_updates: 1 } } '
        'variant { name: "marla-last-action" warm_start_kind: "fusion" } }\n'
        "sampling_cost: [0.02, 0.05]\nseeds: 2\nagent_steps: 1500\nworkers: 0\neval_episodes: 1000\n"
        'classical: ["threshold", "fusion", "pooled"]\nclassical_p: [0.8, 0.9]\n')
    out = tmp / "out"
    made = subprocess.run([marla, "experiment", "--suite", str(suite), "--out", str(out)], capture_output=True,
                          text=True, timeout=240)
    if made.returncode != 0:
        sys.exit(f"marla experiment failed ({made.returncode}):\n{made.stdout}\n{made.stderr}")
    cmd = [sys.executable, str(script), str(out), "--episodes", "1500", "--seed", "99", "--greedy", "--jobs", "2",
           "--marla", marla]
    first = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    if first.returncode != 0:
        sys.exit(f"first run failed ({first.returncode}):\n{first.stdout}\n{first.stderr}")
    results = json.loads((out / "results.json").read_text())
    paired = json.loads((out / "paired-greedy.json").read_text())
    if len(paired["rows"]) != 4:
        errors.append(f"{len(paired['rows'])} rows, expected 2 costs x 2 seeds")
    for row in paired["rows"]:
        rows = results["classical"][row["scenario"]]["c%g" % row["sampling_cost"]]
        decentralized = [r for kind in ("threshold", "fusion") for r in rows[kind]]
        best = min(decentralized, key=lambda r: r["bayes_risk"])
        if row["rule"] != best["policy"]:
            errors.append(f"{row['scenario']} c={row['sampling_cost']}: paired with {row['rule']}, best is "
                          f"{best['policy']}")
        if min(r["bayes_risk"] for r in rows["pooled"]) >= best["bayes_risk"]:
            errors.append("pooled is not below the best decentralized rule, so the test cannot tell it was left out")
        cell_dir = out / "cells" / row["scenario"] / "marla-last-action" / ("c%g" % row["sampling_cost"]) / \
            ("seed%d" % row["seed"])
        report = json.loads((cell_dir / "paired-greedy-99.json").read_text())
        by_policy = {r["policy"]: r for r in report["sweep"]}
        rule_risk = by_policy[row["rule"]]["bayes_risk"]
        if abs(row["minus_rule"] - (row["bayes_risk"] - rule_risk)) > 1e-9:
            errors.append(f"minus_rule {row['minus_rule']} is not {row['bayes_risk']} - {rule_risk}")
        if report.get("episodes", 1500) != 1500 or not row["minus_rule_ci95"] > 0:
            errors.append(f"evaluation not on 1500 episodes with an interval: {report.get('episodes')}, "
                          f"{row['minus_rule_ci95']}")
    if "runs: below the rule in" not in first.stdout or first.stdout.count("| m3 |") != 2:
        errors.append(f"table not printed as expected:\n{first.stdout}")
    second = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if second.returncode != 0 or "+ " in second.stdout:
        errors.append(f"rerun evaluated again or failed ({second.returncode}):\n{second.stdout}\n{second.stderr}")
    if json.loads((out / "paired-greedy.json").read_text()) != paired:
        errors.append("rerun changed paired-greedy.json")
    # Pairing on the suite's own episodes is refused, naming the flag.
    own = subprocess.run(cmd[:3] + ["--seed", str(results["eval_seed"]), "--marla", marla], capture_output=True,
                         text=True, timeout=60)
    if own.returncode == 0 or "--seed" not in own.stderr or "eval_seed" not in own.stderr:
        errors.append(f"pairing on the suite's episodes: exit {own.returncode}, stderr {own.stderr!r}")
if errors:
    sys.exit("\n".join(errors))
print("pair_with_best: best decentralized rule, paired difference and resume as expected")
