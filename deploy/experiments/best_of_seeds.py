#!/usr/bin/python3
"""Train one config under several seeds, select on held-out episodes, test on fresh ones.

Usage: best_of_seeds.py --config C --seeds N --steps S --out DIR [options]

PPO from a warm start moves a team by less than its seed-to-seed spread (README "Beating
fusion"), so a single training seed says little. This trains seeds 1..N (`marla train`, each
into DIR/run-<seed>, skipped when DIR/run-<seed>/final.ckpt exists, so a rerun resumes), then:
  1. selection: evaluates every run's best.ckpt on the same --episodes validation episodes
     (--validation-seed) and picks the lowest Bayes risk (DIR/select.json);
  2. test: evaluates the selected checkpoint and the --baseline sweep on other episodes
     (--test-seed), paired with --paired-with (DIR/test.json, DIR/test.txt).
The test episodes play no part in training or selection. Each run's best.ckpt was itself chosen
on its own validation stream when the config has runtime.validation_episodes. Commands are
printed as they run; every number printed comes from `marla eval`.
"""
import argparse
import json
import os
import re
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True, help="experiment config (protobuf text)")
    p.add_argument("--seeds", type=int, default=5, help="training seeds 1..N (default 5)")
    p.add_argument("--steps", type=int, required=True, help="agent-steps per training")
    p.add_argument("--out", required=True, help="output directory (resumable)")
    p.add_argument("--jobs", type=int, default=1, help="trainings at once (default 1)")
    p.add_argument("--episodes", type=int, default=100000, help="episodes of selection and of test")
    p.add_argument("--validation-seed", type=int, default=2002)
    p.add_argument("--test-seed", type=int, default=1001)
    p.add_argument("--baseline", default="fusion:0.85,0.88,0.9,0.92",
                   help="classical policies evaluated next to the selected team (a --sweep list)")
    p.add_argument("--paired-with", default="fusion:0.9", help="one policy of --baseline")
    p.add_argument("--sampled", action="store_true", help="sample actions (default: --greedy)")
    p.add_argument("--marla", default=os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                                   "..", "..", "build", "bin", "marla"))
    args = p.parse_args(argv)
    if args.seeds < 1:
        p.error(f"--seeds {args.seeds}: need at least 1")
    if args.steps < 1:
        p.error(f"--steps {args.steps}: need at least 1")
    if args.episodes < 1:
        p.error(f"--episodes {args.episodes}: need at least 1")
    if args.jobs < 1:
        p.error(f"--jobs {args.jobs}: need at least 1")
    if args.validation_seed == args.test_seed:
        p.error(f"--validation-seed and --test-seed are both {args.test_seed}: the test must use other episodes")
    if not os.path.isfile(args.config):
        p.error(f"--config {args.config}: no such file")
    if not os.access(args.marla, os.X_OK):
        p.error(f"--marla {args.marla}: not an executable (build first, or pass --marla)")
    return args


def seeded_config(text, seed):
    """The config text with its top-level `seed:` replaced (protobuf text refuses a field twice)."""
    kept = [line for line in text.splitlines() if not re.match(r"^\s*seed\s*:", line)]
    return "\n".join(kept) + f"\nseed: {seed}\n"


def run(cmd, log):
    """Runs cmd with its output in the file `log`; a failure stops the script, naming both."""
    print("+ " + " ".join(cmd), flush=True)
    with open(log, "w") as sink:
        done = subprocess.run(cmd, stdout=sink, stderr=subprocess.STDOUT)
    if done.returncode != 0:
        raise SystemExit(f"best_of_seeds: exit status {done.returncode} (log: {log}): {' '.join(cmd)}")


def train(args, seed):
    run_dir = os.path.join(args.out, f"run-{seed}")
    if os.path.exists(os.path.join(run_dir, "final.ckpt")):
        print(f"seed {seed}: {run_dir}/final.ckpt exists, training skipped", flush=True)
        return run_dir
    config = os.path.join(args.out, f"seed-{seed}.textproto")
    with open(args.config) as f:
        text = f.read()
    with open(config, "w") as f:
        f.write(seeded_config(text, seed))
    common = ["--workers", "0", "--steps", str(args.steps), "--eval-episodes", "0"]
    ckpts = os.path.join(run_dir, "checkpoints")
    if os.path.isdir(ckpts) and any(n.endswith(".ckpt") for n in os.listdir(ckpts)):
        cmd = [args.marla, "train", "--resume", run_dir] + common  # an interrupted training
    else:
        if os.path.isdir(run_dir):
            shutil.rmtree(run_dir)  # stopped before its first checkpoint: nothing to resume
        cmd = [args.marla, "train", "--config", config, "--run-dir", run_dir] + common
    run(cmd, log=os.path.join(args.out, f"train-{seed}.log"))
    return run_dir


def evaluate(args, sweep, seed, name, paired_with=None):
    cmd = [args.marla, "eval", "--config", args.config, "--sweep", ",".join(sweep), "--episodes",
           str(args.episodes), "--seed", str(seed), "--json", os.path.join(args.out, name + ".json")]
    if not args.sampled:
        cmd.append("--greedy")
    if paired_with:
        cmd += ["--paired-with", paired_with]
    run(cmd, log=os.path.join(args.out, name + ".txt"))
    with open(os.path.join(args.out, name + ".json")) as f:
        return json.load(f)


def main(argv):
    args = parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    seeds = range(1, args.seeds + 1)
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        run_dirs = list(pool.map(lambda s: train(args, s), seeds))
    # best.ckpt exists once some checkpoint was the best so far; a run too short for that has
    # only its final checkpoint.
    checkpoints = [f"checkpoint:{os.path.join(d, 'best.ckpt' if os.path.exists(os.path.join(d, 'best.ckpt')) else 'final.ckpt')}"
                   for d in run_dirs]
    selection = evaluate(args, checkpoints, args.validation_seed, "select")
    rows = selection["sweep"][: len(checkpoints)]
    best = min(range(len(rows)), key=lambda i: rows[i]["bayes_risk"])
    print(f"selection ({args.episodes} episodes, seed {args.validation_seed}):")
    for i, row in enumerate(rows):
        mark = "*" if i == best else " "
        print(f" {mark}seed {i + 1}: {row['bayes_risk']:.4f} ± {row['bayes_risk_ci95']:.4f}")
    test = evaluate(args, [checkpoints[best], args.baseline], args.test_seed, "test", args.paired_with)
    print(f"test ({args.episodes} fresh episodes, seed {args.test_seed}), minus {args.paired_with} paired:")
    for row in test["sweep"]:
        print(f"  {row['policy']:60s} {row['bayes_risk']:.4f} ± {row['bayes_risk_ci95']:.4f}  "
              f"{row['minus_paired_with']:+.4f} ± {row['minus_paired_with_ci95']:.4f}")
    summary = {"selected_seed": best + 1, "selected": checkpoints[best], "command": " ".join(sys.argv)}
    with open(os.path.join(args.out, "selected.json"), "w") as f:
        json.dump(summary, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
