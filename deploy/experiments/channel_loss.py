#!/usr/bin/python3
"""Bayes risk against message loss: every policy on the same held-out episodes at each loss.

Usage: channel_loss.py --config C --out DIR [--policy NAME=SPEC ...] [options]

For each --loss value, runs `marla eval --config C --channel-loss L --sweep <the policies>
--paired-with <the first policy>` on the same --episodes episodes (--seed), so every point of
one loss shares its episodes and every loss shares the episodes' samples (losses are drawn from
streams of their own). Writes DIR/loss-<L>.json (marla eval --json, skipped when present, so a
rerun only redraws), DIR/results.md (the table, with the command of each row) and
DIR/figures/bayes_risk_vs_loss.{png,svg}. A policy is NAME=SPEC (SPEC as marla eval takes it,
e.g. team=checkpoint:runs/x/final.ckpt) or a bare SPEC named by itself.
"""
import argparse
import json
import os
import subprocess
import sys


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True, help="experiment config (protobuf text)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--policy", action="append", default=[],
                   help="NAME=SPEC or SPEC; repeat (default fusion:0.9 and aif:0.95)")
    p.add_argument("--loss", default="0,0.01,0.05,0.2,0.5", help="comma-separated loss probabilities")
    p.add_argument("--episodes", type=int, default=20000)
    p.add_argument("--seed", type=int, default=1001)
    p.add_argument("--about", action="append", default=[],
                   help="a line for results.md saying where a policy comes from (repeat)")
    p.add_argument("--marla", default=os.path.join(os.path.dirname(__file__), "..", "..", "build", "bin", "marla"))
    return p.parse_args(argv)


def main(argv):
    a = parse_args(argv)
    policies = []
    for text in a.policy or ["fusion:0.9", "aif:0.95"]:
        name, _, spec = text.partition("=") if "=" in text else (text, "", text)
        policies.append((name, spec))
    losses = [x.strip() for x in a.loss.split(",") if x.strip()]
    os.makedirs(os.path.join(a.out, "figures"), exist_ok=True)
    results = {}
    commands = {}
    for loss in losses:
        path = os.path.join(a.out, f"loss-{loss}.json")
        # --other-scenario: the checkpoints among the policies were trained at one loss and are played at each.
        cmd = [a.marla, "eval", "--config", a.config, "--channel-loss", loss, "--other-scenario",
               "--episodes", str(a.episodes), "--seed", str(a.seed), "--sweep", ",".join(s for _, s in policies), "--paired-with",
               policies[0][1], "--json", path]
        commands[loss] = "build/bin/marla " + " ".join(cmd[1:])
        if not os.path.exists(path):
            print("+ " + " ".join(cmd), file=sys.stderr, flush=True)
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        with open(path) as f:
            results[loss] = json.load(f)

    def row(loss, spec):
        for r in results[loss]["sweep"]:
            if r["policy"] == spec:
                return r
        raise SystemExit(f"{spec} missing from loss-{loss}.json: delete it and rerun")

    lines = [f"# Bayes risk against message loss ({os.path.basename(a.config)})", "",
             f"{a.episodes} held-out episodes per point (seed {a.seed}), the same at every loss; "
             "± is a 95% CI; the paired column is the difference to "
             f"{policies[0][0]} on the same episodes.", ""] + [f"- {t}" for t in a.about] + ([""] if a.about else []) + [
             "| loss | " + " | ".join(n for n, _ in policies) + " | " +
             " | ".join(f"{n} − {policies[0][0]}" for n, _ in policies[1:]) + " |",
             "|---|" + "---|" * (2 * len(policies) - 1)]
    for loss in losses:
        cells = [f"{row(loss, s)['bayes_risk']:.4f} ± {row(loss, s)['bayes_risk_ci95']:.4f}" for _, s in policies]
        paired = [f"{row(loss, s)['minus_paired_with']:+.4f} ± {row(loss, s)['minus_paired_with_ci95']:.4f}"
                  for _, s in policies[1:]]
        lines.append(f"| {loss} | " + " | ".join(cells + paired) + " |")
    lines += ["", "Commands (`channel_loss.py` runs them):", ""]
    lines += [f"- `{commands[loss]}`" for loss in losses]
    lines += ["", "Policies: " + ", ".join(f"{n} = `{s}`" for n, s in policies), "",
              "![Bayes risk against loss](figures/bayes_risk_vs_loss.png)", ""]
    with open(os.path.join(a.out, "results.md"), "w") as f:
        f.write("\n".join(lines))

    import matplotlib
    matplotlib.use("Agg")
    matplotlib.rcParams["svg.hashsalt"] = "marla"  # stable SVG ids
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    x = [float(v) for v in losses]
    for name, spec in policies:
        y = [row(l, spec)["bayes_risk"] for l in losses]
        e = [row(l, spec)["bayes_risk_ci95"] for l in losses]
        ax.errorbar(x, y, yerr=e, marker="o", capsize=3, label=name)
    ax.set_xlabel("message loss probability (each link, each round)")
    ax.set_ylabel("Bayes risk")
    ax.set_title(os.path.basename(a.config))
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    for ext in ("png", "svg"):
        fig.savefig(os.path.join(a.out, "figures", f"bayes_risk_vs_loss.{ext}"),
                    metadata={"Date": None} if ext == "svg" else {"Software": None})
    print(os.path.join(a.out, "results.md"))


if __name__ == "__main__":
    main(sys.argv[1:])
