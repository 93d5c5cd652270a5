#!/usr/bin/python3
"""deploy/experiments/best_of_seeds.py on a tiny scenario: it selects the seed that did best on
the validation episodes, tests that one on other episodes, resumes without retraining, and
refuses a test on the validation episodes.
Usage: best_of_seeds_test.py SOURCE_DIR BIN_DIR"""
import json
import os
import pathlib
import subprocess
import sys
import tempfile

src, bin_dir = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
script = src / "deploy/experiments/best_of_seeds.py"
errors = []
with tempfile.TemporaryDirectory(prefix="marla-best-of-seeds-") as tmp:
    tmp = pathlib.Path(tmp)
    config = tmp / "tiny.textproto"
    config.write_text('name: "tiny"\nseed: 4\nenv { num_processes: 3 sampling_cost: 0.05 }\n'
                      "ppo { batch_steps: 300 minibatch: 64 epochs: 2 rollout_envs: 8 lr: 0.01 }\n"
                      "runtime { checkpoint_every: 1 validation_episodes: 100 }\n")
    out = tmp / "out"
    cmd = [sys.executable, str(script), "--config", str(config), "--seeds", "3", "--steps", "6000",
           "--out", str(out), "--jobs", "2", "--episodes", "3000", "--baseline", "fusion:0.8,0.9",
           "--paired-with", "fusion:0.9", "--marla", str(bin_dir / "marla")]
    first = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    if first.returncode != 0:
        sys.exit(f"first run failed ({first.returncode}):\n{first.stdout}\n{first.stderr}")
    for seed in (1, 2, 3):
        text = (out / f"seed-{seed}.textproto").read_text()
        if text.count("seed:") != 1 or f"seed: {seed}" not in text:
            errors.append(f"seed-{seed}.textproto does not carry exactly seed {seed}:\n{text}")
    rows = json.loads((out / "select.json").read_text())["sweep"]
    risks = [r["bayes_risk"] for r in rows]
    selected = json.loads((out / "selected.json").read_text())
    if selected["selected_seed"] != 1 + risks.index(min(risks)):
        errors.append(f"selected seed {selected['selected_seed']}, validation risks {risks}")
    test = json.loads((out / "test.json").read_text())
    policies = [r["policy"] for r in test["sweep"]]
    if not policies[0].startswith(selected["selected"]) or policies[1:] != ["fusion:0.8", "fusion:0.9"]:
        errors.append(f"test evaluated {policies}, selected {selected['selected']}")
    if test.get("seed") is not None and test["seed"] != 1001:
        errors.append(f"test on seed {test['seed']}")
    # A rerun trains nothing and selects the same seed.
    mtimes = {s: os.path.getmtime(out / f"run-{s}" / "final.ckpt") for s in (1, 2, 3)}
    second = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    if second.returncode != 0:
        errors.append(f"rerun failed ({second.returncode}): {second.stderr}")
    if second.stdout.count("training skipped") != 3:
        errors.append(f"rerun did not skip the three trainings:\n{second.stdout}")
    if any(os.path.getmtime(out / f"run-{s}" / "final.ckpt") != t for s, t in mtimes.items()):
        errors.append("rerun rewrote a final checkpoint")
    if json.loads((out / "selected.json").read_text())["selected_seed"] != selected["selected_seed"]:
        errors.append("rerun selected another seed")
    # Testing on the selection's own episodes is refused, naming the flags.
    bad = subprocess.run(cmd + ["--validation-seed", "7", "--test-seed", "7"], capture_output=True, text=True,
                         timeout=60)
    if bad.returncode != 2 or "--validation-seed" not in bad.stderr or "7" not in bad.stderr:
        errors.append(f"same seeds: exit {bad.returncode}, stderr {bad.stderr!r}")
if errors:
    sys.exit("\n".join(errors))
print("best_of_seeds: selection, test, resume and refusal as expected")
