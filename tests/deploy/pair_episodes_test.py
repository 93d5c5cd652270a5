#!/usr/bin/python3
"""deploy/experiments/pair_episodes.py: the paired difference of two columns from two files is
their episode-by-episode mean and 95% half-width, and a missing column or a file of another
number of episodes is refused naming it.
Usage: pair_episodes_test.py SOURCE_DIR"""
import math
import pathlib
import subprocess
import sys
import tempfile

script = pathlib.Path(sys.argv[1]) / "deploy/experiments/pair_episodes.py"
errors = []
with tempfile.TemporaryDirectory(prefix="marla-pair-episodes-") as tmp:
    tmp = pathlib.Path(tmp)
    a, b, short = tmp / "a.csv", tmp / "b.csv", tmp / "short.csv"
    a.write_text("episode,fusion:0.95\n0,1.0\n1,0.5\n2,0.25\n3,2.0\n")
    b.write_text("episode,checkpoint:run/final.ckpt (greedy),other\n0,0.5,9\n1,0.5,9\n2,0.75,9\n3,1.0,9\n")
    short.write_text("episode,fusion:0.95\n0,1.0\n")
    run = lambda *args: subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True, timeout=60)
    out = run(f"{a}:fusion:0.95", f"{b}:checkpoint:run/final.ckpt (greedy)")
    d = [0.5 - 1.0, 0.5 - 0.5, 0.75 - 0.25, 1.0 - 2.0]
    mean = sum(d) / 4
    ci = 1.96 * math.sqrt(sum((x - mean) ** 2 for x in d) / 3 / 4)
    want = f"minus {a}:fusion:0.95: {mean:+.4f} ± {ci:.4f}"
    if out.returncode != 0 or want not in out.stdout:
        errors.append(f"expected '{want}', got rc {out.returncode}:\n{out.stdout}{out.stderr}")
    if f"{a}:fusion:0.95: 0.9375 over 4 episodes" not in out.stdout:
        errors.append(f"the first column's mean is missing:\n{out.stdout}")
    missing = run(f"{a}:fusion:0.95", f"{b}:aif:0.9")
    if missing.returncode != 2 or "no column 'aif:0.9'" not in missing.stderr:
        errors.append(f"a missing column was not refused by name: rc {missing.returncode} {missing.stderr}")
    other = run(f"{a}:fusion:0.95", f"{short}:fusion:0.95")
    if other.returncode != 2 or "1 episodes" not in other.stderr:
        errors.append(f"files of other lengths were not refused: rc {other.returncode} {other.stderr}")
if errors:
    sys.exit("\n".join(errors))
print("pair_episodes: ok")
