#!/usr/bin/python3
"""Pair each trained cell of a suite with its cell's best decentralized rule, on fresh episodes.

Usage: pair_with_best.py OUT [--variant V] [--episodes N] [--seed S] [--greedy] [--jobs J]

OUT is a `marla experiment --out` directory. For every cell of variant V (default
marla-last-action), RULE is the classical policy with the lowest Bayes risk at the cell's
scenario and cost in OUT/results.json, among the decentralized rows (every kind but pooled).
The cell's final checkpoint and RULE are then played on N episodes of root seed S, which no
training run and no suite evaluation used (the suites evaluate on eval_seed, 777 by default),
with common random numbers, and the paired difference (cell minus RULE) and its 95% CI are
read off `marla eval --json`:

  build/bin/marla eval --config CELL/run/config.textproto --episodes N --seed S \\
    --sweep checkpoint:CELL/run/final.ckpt,RULE --paired-with RULE [--greedy]

Writes OUT/paired[-greedy].json and prints a Markdown table (one column per training seed),
each entry marked "below", "level" or "behind" by whether the interval excludes zero. Each
evaluation's JSON is kept beside the cell (CELL/paired[-greedy]-SEED.json), and a rerun reuses it,
so an interrupted run resumes.
"""
import argparse
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", help="a marla experiment --out directory")
    p.add_argument("--variant", default="marla-last-action", help="the cells paired (default marla-last-action)")
    p.add_argument("--episodes", type=int, default=20000, help="fresh episodes per cell (default 20000)")
    p.add_argument("--seed", type=int, default=4242, help="root seed of the fresh episodes (default 4242)")
    p.add_argument("--greedy", action="store_true", help="the checkpoint takes its most likely action")
    p.add_argument("--jobs", type=int, default=1, help="evaluations at once (default 1)")
    p.add_argument("--marla", default=os.path.join("build", "bin", "marla"), help="the marla binary")
    return p.parse_args(argv)


def best_rule(classical, scenario, cost_key):
    """The (policy, bayes_risk) of the lowest-risk decentralized row at a scenario and cost."""
    rows = [row for kind_rows in classical.get(scenario, {}).get(cost_key, {}).values()
            for row in kind_rows if not row["centralized"]]
    if not rows:
        raise SystemExit(f"pair_with_best.py: no decentralized classical rows for {scenario} {cost_key}")
    best = min(rows, key=lambda row: row["bayes_risk"])
    return best["policy"], best["bayes_risk"]


def cost_key(cost):
    return "c%g" % cost


def pair_cell(args, out, cell, rule):
    run_dir = os.path.join(out, cell["run_dir"])
    cell_dir = os.path.dirname(run_dir)
    suffix = "-greedy" if args.greedy else ""
    result_path = os.path.join(cell_dir, f"paired{suffix}-{args.seed}.json")
    checkpoint = "checkpoint:" + os.path.join(run_dir, "final.ckpt")
    if not os.path.exists(result_path):
        command = [args.marla, "eval", "--config", os.path.join(run_dir, "config.textproto"),
                   "--episodes", str(args.episodes), "--seed", str(args.seed),
                   "--sweep", checkpoint + "," + rule, "--paired-with", rule, "--json", result_path + ".tmp"]
        if args.greedy:
            command.append("--greedy")
        print("+ " + " ".join(command), flush=True)
        if subprocess.run(command, stdout=subprocess.DEVNULL).returncode != 0:
            raise SystemExit(f"pair_with_best.py: the evaluation of {cell_dir} failed (command above)")
        os.replace(result_path + ".tmp", result_path)
    with open(result_path) as f:
        report = json.load(f)
    # `marla eval --greedy` names a learned policy "checkpoint:PATH (greedy)".
    row = next(r for r in report["sweep"] if r["policy"].startswith(checkpoint))
    return {"scenario": cell["scenario"], "sampling_cost": cell["sampling_cost"], "seed": cell["seed"],
            "rule": rule, "bayes_risk": row["bayes_risk"], "minus_rule": row["minus_paired_with"],
            "minus_rule_ci95": row["minus_paired_with_ci95"]}


def verdict(row):
    low = row["minus_rule"] - row["minus_rule_ci95"]
    high = row["minus_rule"] + row["minus_rule_ci95"]
    return "below" if high < 0 else "behind" if low > 0 else "level"


def table(rows):
    seeds = sorted({r["seed"] for r in rows})
    lines = ["| scenario | c | RULE | " + " | ".join(f"seed {s}" for s in seeds) + " |",
             "|---|---|---|" + "---|" * len(seeds)]
    keys = []
    for r in rows:
        if (r["scenario"], r["sampling_cost"]) not in keys:
            keys.append((r["scenario"], r["sampling_cost"]))
    for scenario, cost in keys:
        cells = {r["seed"]: r for r in rows if r["scenario"] == scenario and r["sampling_cost"] == cost}
        rule = next(iter(cells.values()))["rule"]
        entries = []
        for s in seeds:
            r = cells.get(s)
            entries.append("" if r is None else
                           "%+.4f ± %.4f (%s)" % (r["minus_rule"], r["minus_rule_ci95"], verdict(r)))
        lines.append(f"| {scenario} | {cost:g} | {rule} | " + " | ".join(entries) + " |")
    counts = {v: sum(1 for r in rows if verdict(r) == v) for v in ("below", "level", "behind")}
    lines.append("")
    lines.append("%d runs: below the rule in %d, level in %d, behind in %d." %
                 (len(rows), counts["below"], counts["level"], counts["behind"]))
    return "\n".join(lines)


def main(argv):
    args = parse_args(argv)
    results_path = os.path.join(args.out, "results.json")
    try:
        with open(results_path) as f:
            results = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise SystemExit(f"pair_with_best.py: {results_path}: not a marla experiment output ({e})")
    if args.seed == results.get("eval_seed"):
        raise SystemExit(f"pair_with_best.py: --seed {args.seed} is the suite's eval_seed: the rules were chosen on "
                         "those episodes; pair on fresh ones")
    cells = [c for c in results["cells"] if c["variant"] == args.variant]
    if not cells:
        raise SystemExit(f"pair_with_best.py: no cells of variant {args.variant!r} in {args.out}/results.json")
    jobs = [(c, best_rule(results["classical"], c["scenario"], cost_key(c["sampling_cost"]))[0]) for c in cells]
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        rows = list(pool.map(lambda job: pair_cell(args, args.out, *job), jobs))
    suffix = "-greedy" if args.greedy else ""
    summary = {"episodes": args.episodes, "seed": args.seed, "greedy": args.greedy, "variant": args.variant,
               "rows": rows}
    with open(os.path.join(args.out, f"paired{suffix}.json"), "w") as f:
        json.dump(summary, f, indent=1)
    print(table(rows))


if __name__ == "__main__":
    main(sys.argv[1:])
