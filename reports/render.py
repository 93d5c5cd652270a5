#!/usr/bin/python3
"""Draws DIR/episode.csv (process ids 0-based, as in configs) and DIR/episode.json (written by `marla render`) as the paper's Fig. 3:
one column per agent; rows: (a) posterior of every process over time, (b) the action of each
step, (c) the noisy measurement of each step. Writes DIR/episode.png and DIR/episode.svg.
Usage: render.py DIR"""
import csv
import json
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

plt.rcParams["svg.hashsalt"] = "marla"  # the same episode gives the same SVG bytes


def main(out):
    with open(os.path.join(out, "episode.json")) as f:
        meta = json.load(f)
    m, k, anomaly = meta["num_processes"], meta["num_agents"], meta["anomaly"]
    rows = [[] for _ in range(k)]
    with open(os.path.join(out, "episode.csv")) as f:
        for r in csv.DictReader(f):
            rows[int(r["agent"])].append(r)
    fig, axes = plt.subplots(3, k, figsize=(5.5 * k, 8), sharex=True, squeeze=False)
    for a in range(k):
        rs = rows[a]
        steps = [int(r["step"]) for r in rs]
        ax = axes[0][a]
        for i in range(m):
            ax.plot(steps, [float(r[f"posterior_{i}"]) for r in rs], lw=2.2 if i == anomaly else 1,
                    color="C3" if i == anomaly else None, alpha=1 if i == anomaly else 0.6,
                    label=f"process {i}" + (" (anomaly)" if i == anomaly else ""))
        ax.set_ylabel("posterior")
        decl = meta.get("declarations", [None] * k)[a]
        ax.set_title(f"agent {a + 1}: declared " + ("'not mine'" if decl == -1 else f"process {decl}")
                     + f", {meta.get('samples', [0] * k)[a]} samples")
        if a == k - 1:
            ax.legend(fontsize=6, loc="center left", bbox_to_anchor=(1, 0.5))
        acted = [(int(r["step"]), int(r["action"])) for r in rs if int(r["action"]) >= 0]
        ax = axes[1][a]
        samples = [(s, x) for s, x in acted if x < meta["stop_action"]]
        stops = [(s, x) for s, x in acted if x >= meta["stop_action"]]
        ax.scatter([s for s, _ in samples], [x for _, x in samples], s=10, c=["C3" if x == anomaly else "C0"
                                                                              for _, x in samples])
        for s, _ in stops:
            ax.axvline(s, color="k", ls="--", lw=1)
        ax.set_ylabel("process sampled")
        ax.set_yticks(range(m))
        ax = axes[2][a]
        obs = [(int(r["step"]), float(r["observation"]), int(r["sampled"])) for r in rs if int(r["sampled"]) >= 0]
        ax.scatter([s for s, _, _ in obs], [o for _, o, _ in obs], s=10,
                   c=["C3" if i == anomaly else "C0" for _, _, i in obs])
        ax.axhline(0, color="gray", lw=0.5)
        ax.set_ylabel("measurement")
        ax.set_xlabel("step")
    fig.suptitle(f"{meta['policy']}, seed {meta['seed']} episode {meta['episode']}: anomaly in process {anomaly}, "
                 f"Bayes risk {meta.get('bayes_risk', float('nan')):.3f}\n{meta['scenario']}", fontsize=9)
    for ext in ("png", "svg"):
        fig.savefig(os.path.join(out, f"episode.{ext}"), dpi=110, bbox_inches="tight",
                    metadata={"Date": None} if ext == "svg" else None)
    print(f"render.py: wrote {os.path.join(out, 'episode.png')} and .svg")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    sys.exit(main(sys.argv[1]))
