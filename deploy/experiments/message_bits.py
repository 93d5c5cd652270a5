#!/usr/bin/python3
"""Bayes risk against bits per message: each message scheme's best classical rule on the same episodes.

Usage: message_bits.py --config C --out DIR [--cost c ...] [--team SCHEME=PATH ...] [options]

For each cost and scheme (NONE: 0 bits; LAST_ACTION; QUANTIZED_EVIDENCE with 1 to 4 bits of each
sample; LEARNED_SYMBOLS with 1 to 3 bits, which no rule reads: a trained team's own code),
runs `marla eval --config C --sampling-cost c --messages S [--evidence-bits Q | --symbol-bits B] --sweep
<the scheme's rules> --episode-risks DIR/episode-risks/c<c>-<scheme>.csv --json DIR/c<c>-<scheme>.json`
on the
same --episodes episodes (--seed): the same anomalies and noise streams under every scheme. Each
rule is taken at its best P; every scheme's best rule is then paired, episode by episode, with
the best LAST_ACTION rule (the paper's scheme). pooled, which needs no channel, is the bound.
A --team (a checkpoint or run directory trained on SCHEME, one of the names below, at the first
--cost) is played there, greedy and sampled, on the same episodes, and paired with both its
scheme's best rule and the best LAST_ACTION rule.
Writes DIR/results.md (the table, with each command) and DIR/figures/bayes_risk_vs_bits.{png,svg}.
An evaluation whose two files are present is not rerun, so an interrupted run resumes where it
stopped (the episode files are large and not kept in git: a fresh clone reruns them all).
"""
import argparse
import csv
import json
import os
import subprocess
import sys

from pair_episodes import paired  # the same directory: a script's sys.path[0]

P = "0.7,0.8,0.9,0.95,0.97,0.99,0.995,0.998"
SCHEMES = [  # name, --messages, its other flags, the rules that read it
    ("none", "NONE", [], ["threshold"]),
    # No rule reads a learned code: the classical rules send symbol 0 and play as threshold does.
    ("symbols-1", "LEARNED_SYMBOLS", ["--symbol-bits", "1"], ["threshold"]),
    ("symbols-2", "LEARNED_SYMBOLS", ["--symbol-bits", "2"], ["threshold"]),
    ("symbols-3", "LEARNED_SYMBOLS", ["--symbol-bits", "3"], ["threshold"]),
    ("last-action", "LAST_ACTION", [], ["fusion", "aif", "aif-echo"]),
    ("quantized-1", "QUANTIZED_EVIDENCE", ["--evidence-bits", "1"], ["fusion", "aif", "aif-echo"]),
    ("quantized-2", "QUANTIZED_EVIDENCE", ["--evidence-bits", "2"], ["fusion", "aif", "aif-echo"]),
    ("quantized-3", "QUANTIZED_EVIDENCE", ["--evidence-bits", "3"], ["fusion", "aif", "aif-echo"]),
    ("quantized-4", "QUANTIZED_EVIDENCE", ["--evidence-bits", "4"], ["fusion", "aif", "aif-echo"]),
]


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True, help="experiment config (protobuf text)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--cost", action="append", default=[], help="sampling cost c; repeat (default 0.01 and 0.001)")
    p.add_argument("--team", action="append", default=[], help="SCHEME=PATH: a trained team to add; repeat")
    p.add_argument("--about", action="append", default=[],
                   help="a line for results.md saying where a team comes from (repeat)")
    p.add_argument("--episodes", type=int, default=20000)
    p.add_argument("--seed", type=int, default=1001)
    p.add_argument("--marla", default=os.path.join(os.path.dirname(__file__), "..", "..", "build", "bin", "marla"))
    return p.parse_args(argv)


def main(argv):
    a = parse_args(argv)
    costs = a.cost or ["0.01", "0.001"]
    os.makedirs(os.path.join(a.out, "figures"), exist_ok=True)
    os.makedirs(os.path.join(a.out, "episode-risks"), exist_ok=True)
    results, risks, commands = {}, {}, {}
    for c in costs:
        for name, messages, flags, kinds in SCHEMES:
            sweep = ",".join(f"{k}:{P}" for k in kinds + (["pooled"] if name == "last-action" else []))
            stem = os.path.join(a.out, f"c{c}-{name}")
            episodes_csv = os.path.join(a.out, "episode-risks", f"c{c}-{name}.csv")
            cmd = [a.marla, "eval", "--config", a.config, "--sampling-cost", c, "--messages", messages,
                   "--episodes", str(a.episodes), "--seed", str(a.seed), "--sweep", sweep,
                   "--json", stem + ".json", "--episode-risks", episodes_csv]
            cmd[cmd.index("--episodes"):cmd.index("--episodes")] = flags
            commands[(c, name)] = "build/bin/marla " + " ".join(cmd[1:])
            if not (os.path.exists(stem + ".json") and os.path.exists(episodes_csv)):
                print("+ " + " ".join(cmd), file=sys.stderr, flush=True)
                subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            with open(stem + ".json") as f:
                results[(c, name)] = json.load(f)
            with open(episodes_csv) as f:
                rows = list(csv.reader(f))
            risks[(c, name)] = {col: [float(r[i]) for r in rows[1:]] for i, col in enumerate(rows[0]) if i > 0}

    teams = []  # (cost, scheme, label, policy row, episode risks)
    for i, text in enumerate(a.team):
        scheme, _, path = text.partition("=")
        known = {n: (m, f) for n, m, f, _ in SCHEMES}
        if scheme not in known or not path:
            raise SystemExit(f"--team {text!r}: expected SCHEME=PATH, SCHEME one of {', '.join(known)}")
        messages, flags = known[scheme]
        for c in costs[:1]:
            for mode in ("greedy", "sampled"):
                stem = os.path.join(a.out, f"c{c}-{scheme}-team{i + 1}-{mode}")
                episodes_csv = os.path.join(a.out, "episode-risks", os.path.basename(stem) + ".csv")
                cmd = [a.marla, "eval", "--config", a.config, "--sampling-cost", c, "--messages", messages,
                       "--episodes", str(a.episodes), "--seed", str(a.seed), "--policy", "checkpoint:" + path,
                       "--json", stem + ".json", "--episode-risks", episodes_csv]
                cmd[cmd.index("--episodes"):cmd.index("--episodes")] = flags
                if mode == "greedy":
                    cmd.append("--greedy")
                commands[(c, f"{scheme}-team{i + 1}-{mode}")] = "build/bin/marla " + " ".join(cmd[1:])
                if not (os.path.exists(stem + ".json") and os.path.exists(episodes_csv)):
                    print("+ " + " ".join(cmd), file=sys.stderr, flush=True)
                    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
                with open(stem + ".json") as f:
                    row = json.load(f)
                with open(episodes_csv) as f:
                    values = [float(r[1]) for r in list(csv.reader(f))[1:]]
                teams.append((c, scheme, f"team {i + 1} ({mode})", row, values))

    def best_of(c, name, kind):
        rows = [r for r in results[(c, name)]["sweep"] if r["policy"].split(":")[0] == kind]
        return min(rows, key=lambda r: r["bayes_risk"])

    table = {}  # (c, scheme) -> (bits, [(kind, row)], best row)
    for c in costs:
        for name, _, _, kinds in SCHEMES:
            rules = [(k, best_of(c, name, k)) for k in kinds]
            table[(c, name)] = (results[(c, name)]["sweep"][0]["message_bits"], rules, min((r for _, r in rules), key=lambda r: r["bayes_risk"]))
    lines = [f"# Bayes risk against bits per message ({os.path.basename(a.config)})", "",
             f"{a.episodes} held-out episodes per rule (seed {a.seed}), the same under every scheme; each rule at "
             f"its best P of {P}; ± is a 95% CI. The paired column is the scheme's best rule minus the best "
             "LAST_ACTION rule, episode by episode; a trained team is also paired with its own scheme's best rule. "
             "Gap closed: the share of the fusion (LAST_ACTION) → pooled gap.",
             ""] + [f"- {t}" for t in a.about] + ([""] if a.about else [])
    for c in costs:
        la_best = table[(c, "last-action")][2]
        fusion = best_of(c, "last-action", "fusion")["bayes_risk"]
        pooled = best_of(c, "last-action", "pooled")
        la_risks = risks[(c, "last-action")][la_best["policy"]]
        gap = lambda risk: f"{(fusion - risk) / (fusion - pooled['bayes_risk']):.0%}"
        lines += [f"## c = {c}", "",
                  "| scheme | bits | policy | Bayes risk | minus the best LAST_ACTION rule (paired) | "
                  "minus the scheme's best rule (paired) | gap closed |",
                  "|---|---|---|---|---|---|---|"]
        for name, messages, _, _ in SCHEMES:
            bits, rules, best = table[(c, name)]
            # The gap is between rules that hear their peers: NONE, and LEARNED_SYMBOLS' rules, do not.
            reads_peers = messages not in ("NONE", "LEARNED_SYMBOLS")
            d = paired(risks[(c, name)][best["policy"]], la_risks)
            for kind, r in rules:
                is_best = r is best
                versus = "(reference)" if name == "last-action" else f"{d[0]:+.4f} ± {d[1]:.4f}"
                lines.append(f"| {name} | {bits} | `{r['policy']}`{' (best)' if is_best and len(rules) > 1 else ''} | "
                             f"{r['bayes_risk']:.4f} ± {r['bayes_risk_ci95']:.4f} | "
                             + (versus if is_best else "") + " | | " + (gap(r["bayes_risk"]) if reads_peers else "")
                             + " |")
            for tc, scheme, label, row, values in teams:
                if tc != c or scheme != name:
                    continue
                d_la = paired(values, la_risks)
                d_own = paired(values, risks[(c, name)][best["policy"]])
                lines.append(f"| {name} | {bits} | {label} | {row['bayes_risk']:.4f} ± {row['bayes_risk_ci95']:.4f} | "
                             f"{d_la[0]:+.4f} ± {d_la[1]:.4f} | {d_own[0]:+.4f} ± {d_own[1]:.4f} | "
                             f"{gap(row['bayes_risk']) if reads_peers else ''} |")
        lines += [f"| pooled (no channel; the bound) | — | `{pooled['policy']}` | "
                  f"{pooled['bayes_risk']:.4f} ± {pooled['bayes_risk_ci95']:.4f} | | | 100% |", ""]
    lines += ["Commands (`message_bits.py` runs them):", ""]
    lines += [f"- `{commands[k]}`" for k in sorted(commands)]
    lines += ["", "![Bayes risk against bits per message](figures/bayes_risk_vs_bits.png)", ""]
    with open(os.path.join(a.out, "results.md"), "w") as f:
        f.write("\n".join(lines))

    import matplotlib
    matplotlib.use("Agg")
    matplotlib.rcParams["svg.hashsalt"] = "marla"  # stable SVG ids
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(costs), figsize=(5.5 * len(costs), 4), squeeze=False)
    for ax, c in zip(axes[0], costs):
        quantized = [n for n, m, _, _ in SCHEMES if m == "QUANTIZED_EVIDENCE"]
        for label, names, marker in (("QUANTIZED_EVIDENCE, best rule", quantized, "o"),
                                     ("LAST_ACTION, best rule", ["last-action"], "s")):
            x = [table[(c, n)][0] for n in names]
            y = [table[(c, n)][2]["bayes_risk"] for n in names]
            e = [table[(c, n)][2]["bayes_risk_ci95"] for n in names]
            ax.errorbar(x, y, yerr=e, marker=marker, capsize=3, label=label)
        for mode, marker in (("greedy", "x"), ("sampled", "+")):
            points = [(table[(c, scheme)][0], row) for tc, scheme, label, row, _ in teams
                      if tc == c and label.endswith(f"({mode})") and not scheme.startswith("symbols")]
            if points:
                shift = -0.15 if mode == "greedy" else 0.15  # beside the rule's point, not on it
                ax.errorbar([b + shift for b, _ in points], [r["bayes_risk"] for _, r in points],
                            yerr=[r["bayes_risk_ci95"] for _, r in points], marker=marker, linestyle="none",
                            capsize=3, label=f"trained teams ({mode})")
        pooled = best_of(c, "last-action", "pooled")["bayes_risk"]
        ax.axhline(pooled, color="gray", linestyle="--", label="pooled (bound)")
        # NONE sits far above the rest: named in words, so the axis can show the differences that matter.
        none = table[(c, "none")][2]
        top = max([table[(c, "last-action")][2]["bayes_risk"]] +
                  [r["bayes_risk"] for tc, scheme, _, r, _ in teams if tc == c and not scheme.startswith("symbols")])
        ax.set_ylim(pooled - 0.15 * (top - pooled), top + 0.6 * (top - pooled))
        ax.set_xlim(-0.5, 8.5)
        note = f"NONE (0 bits), {none['policy']}: {none['bayes_risk']:.3f}"
        symbol_teams = [r["bayes_risk"] for tc, scheme, _, r, _ in teams if tc == c and scheme.startswith("symbols")]
        if symbol_teams:
            note += f"\nLEARNED_SYMBOLS teams (1-3 bits): {min(symbol_teams):.3f}-{max(symbol_teams):.3f}"
        ax.annotate(note, xy=(0, top + 0.4 * (top - pooled)), fontsize=8)
        ax.set_xlabel("bits per message")
        ax.set_ylabel("Bayes risk")
        ax.set_title(f"{os.path.basename(a.config)}, c = {c}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    for ext in ("png", "svg"):
        fig.savefig(os.path.join(a.out, "figures", f"bayes_risk_vs_bits.{ext}"),
                    metadata={"Date": None} if ext == "svg" else {"Software": None})
    print(os.path.join(a.out, "results.md"))


if __name__ == "__main__":
    main(sys.argv[1:])
