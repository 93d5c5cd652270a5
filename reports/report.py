#!/usr/bin/python3
"""Figures and tables of a `marla experiment` output directory.

Usage: report.py OUT [OUT ...] [--doc FILE]

For each OUT (written by `marla experiment --suite SUITE --out OUT`) this reads OUT/results.json
and the cells' training curves and writes OUT/results.md and OUT/figures/<scenario>-*.{png,svg}:
error rate vs average sample size, Bayes risk vs sampling cost, training curves. With --doc,
one document with every OUT's results (figure paths relative to it), e.g. docs/results.md.
Nothing here is typed in by hand: every number comes from results.json and OUT/curves.json.

OUT/curves.json holds what the report reads from the cells' run directories (each cell's
metrics.csv columns below, and its actor), written here whenever a run directory is there. A
suite directory of results.json, suite.textproto, curves.json, results.md and figures/ is thus
complete: this script regenerates the same report from it alone (deploy/experiments/publish.sh
copies just those).
"""
import csv
import json
import math
import os
import sys
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import scheme_report  # noqa: E402  (beside this script, in the sources and where the build puts it)

# The same results give the same SVG bytes (no date, fixed element ids), so regenerating the
# report changes only the figures whose data changed.
plt.rcParams["svg.hashsalt"] = "marla"

# Two-sided 95% Student t quantiles by degrees of freedom (seeds - 1).
T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262}

LABELS = {
    "marla-last-action": "MARLA, LAST_ACTION messages",
    "marla-none": "MARLA, no messages",
    "single-agent": "MARLA, single agent",
}


def mean_ci(values):
    n = len(values)
    if n == 0:
        return float("nan"), float("nan")
    m = sum(values) / n
    if n == 1:
        return m, float("nan")
    sd = math.sqrt(sum((v - m) ** 2 for v in values) / (n - 1))
    return m, T95.get(n - 1, 1.96) * sd / math.sqrt(n)


def fmt(m, ci=None, digits=4):
    if m != m:
        return "n/a"
    if ci is None or ci != ci:
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} ± {ci:.{digits}f}"


def per_agent(summary):
    agents = summary["agents"]
    ass = sum(a["avg_samples"] for a in agents) / len(agents)
    err = sum(a["error_rate"] for a in agents) / len(agents)
    return ass, err


def read_metrics(path):
    rows = []
    try:
        with open(path) as f:
            for r in csv.DictReader(f):
                rows.append({k: float(v) for k, v in r.items() if v not in ("", None)})
    except OSError:
        pass
    return rows


# The metrics.csv columns the report reads, in the order curves.json keeps them.
CURVE_COLUMNS = ["agent_steps", "wall_seconds", "bayes_risk"]


def read_run_curve(out, run_dir):
    """The curves.json entry of one cell from its run directory, or None without a metrics.csv."""
    run = os.path.join(out, run_dir)
    rows = read_metrics(os.path.join(run, "metrics.csv"))
    if not rows and not os.path.exists(os.path.join(run, "metrics.csv")):
        return None
    actor = None  # runs from before the ppo.actor field have none in their config (an MLP)
    try:
        with open(os.path.join(run, "config.textproto")) as f:
            if "actor: PERMUTATION_EQUIVARIANT" in f.read():
                actor = "PERMUTATION_EQUIVARIANT"
    except OSError:
        pass
    # Whole numbers without ".0" keep the file small; load_curves reads every value back as float.
    compact = [[int(v) if v.is_integer() else v for v in (r[c] for c in CURVE_COLUMNS)] for r in rows]
    return {"actor": actor, "rows": compact}


def load_curves(out, cells):
    """{run_dir: {"actor": ..., "rows": [{column: value}...]}} for the cells, from their run
    directories where they are there, else from OUT/curves.json; rewrites curves.json when a run
    directory was read, one line per cell in the cells' order (the same data, the same bytes)."""
    path = os.path.join(out, "curves.json")
    kept = {}
    if os.path.exists(path):
        with open(path) as f:
            kept = json.load(f)["cells"]
    curves, read_any = {}, False
    for c in cells:
        fresh = read_run_curve(out, c["run_dir"])
        if fresh is not None:
            read_any = True
            curves[c["run_dir"]] = fresh
        elif c["run_dir"] in kept:
            curves[c["run_dir"]] = kept[c["run_dir"]]
    if read_any:
        body = ",\n".join(f"  {json.dumps(k)}: {json.dumps(v)}" for k, v in curves.items())
        with open(path, "w") as f:
            f.write(f'{{"columns": {json.dumps(CURVE_COLUMNS)},\n "cells": {{\n{body}\n}}}}\n')
    return {k: {"actor": v["actor"], "rows": [dict(zip(CURVE_COLUMNS, map(float, r))) for r in v["rows"]]}
            for k, v in curves.items()}


def rolling(values, n=10):
    out, acc = [], []
    for v in values:
        acc.append(v)
        if len(acc) > n:
            acc.pop(0)
        out.append(sum(acc) / len(acc))
    return out


def time_to_95(rows):
    """Agent-steps and wall seconds until the 10-update moving average of the training Bayes risk
    first comes within 5% of its final level (the mean of the last 10% of updates)."""
    if len(rows) < 10:
        return None
    risk = rolling([r["bayes_risk"] for r in rows])
    tail = risk[-max(1, len(risk) // 10):]
    final = sum(tail) / len(tail)
    for r, avg in zip(rows, risk):
        if avg <= final / 0.95:
            return r["agent_steps"], r["wall_seconds"], final
    return None


def interpolate_ass(curve, error):
    """ASS on a (ASS, error) curve at the given error rate, linear in log(error); None outside."""
    pts = sorted((e, a) for a, e in curve if e > 0)
    for (e0, a0), (e1, a1) in zip(pts, pts[1:]):
        if e0 <= error <= e1 and e1 > e0:
            t = (math.log(error) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return a0 + t * (a1 - a0)
    return None


def save(fig, out, name):
    os.makedirs(os.path.join(out, "figures"), exist_ok=True)
    paths = []
    for ext in ("png", "svg"):
        p = os.path.join(out, "figures", f"{name}.{ext}")
        fig.savefig(p, dpi=110, bbox_inches="tight", metadata={"Date": None} if ext == "svg" else None)
        paths.append(p)
    plt.close(fig)
    return paths


def warm_start_text(kinds):
    return ", warm start from " + " or ".join(kinds) if kinds else ""


def delay_reason(fusion_rows, single_curve, marla_reduction, warm_starts):
    """A data-backed reason why the delay reduction differs from the paper's 15-20%: how much of
    it the channel gives a classical rule that learns nothing (fusion), measured the same way.
    warm_starts: the classical kinds the MARLA cells were warm-started from (e.g. ["aif"])."""
    fusion = []
    for r in fusion_rows:
        a, e = per_agent(r)
        single = interpolate_ass(single_curve, e)
        if single:
            fusion.append(1 - a / single)
    if not fusion:
        return ("fusion's error rates do not overlap the single agent's, so the channel's share cannot be "
                "separated from learning here.")
    f = sum(fusion) / len(fusion)
    if marla_reduction > 0.20:
        return (f"the classical fusion rule, which learns nothing and only folds in the peer's declaration, already "
                f"cuts the delay by {100 * f:.0f}% at equal error (mean over its P sweep, measured the same way), so "
                f"most of MARLA's reduction is what the declaration channel gives any team that heeds it. Our "
                f"MARLA agents are built to heed it (LEARNED declarations{warm_start_text(warm_starts)}); agents that "
                f"use the peer's declaration less, as an actor trained from scratch for the paper's budget may, "
                f"would show a smaller reduction.")
    return (f"fusion cuts the delay by {100 * f:.0f}% at equal error (measured the same way), so the channel allows "
            f"more than MARLA reached here: its training was too short or its actor too weak to use the "
            f"declarations as fusion does.")


def gap_reason(training_curves, marla_cells, none_cells, best_row, best_kind, cost):
    """A data-backed reason why MARLA did not beat the best decentralized classical policy: does it
    lose by stopping too early (more errors) or too late (more samples), and did it learn to use
    the channel at all (vs MARLA without messages)?"""
    ma = [per_agent(x["eval"]) for x in marla_cells]
    a = sum(x for x, _ in ma) / len(ma)
    e = sum(y for _, y in ma) / len(ma)
    ba, be = per_agent(best_row)
    steps = max(x["agent_steps"] for x in marla_cells)
    warm = ", ".join(sorted({x["warm_start"] or "none" for x in marla_cells}))
    how = ("it stops too early: fewer samples per agent" if a < ba else "it samples longer")
    if (a < ba) == (e > be):
        how += f" ({a:.1f} vs {ba:.1f}) but more errors ({e:.4f} vs {be:.4f})"
    else:
        how += f" ({a:.1f} vs {ba:.1f}) and its error rate is {e:.4f} vs {be:.4f}"
    text = (f"compared with {best_kind}:{best_row['p']:g}, {how}, which costs {cost:g} per sample and 1 per wrong "
            f"declaration. ")
    if none_cells:
        mr = sum(x["eval"]["bayes_risk"] for x in marla_cells) / len(marla_cells)
        nr = sum(x["eval"]["bayes_risk"] for x in none_cells) / len(none_cells)
        text += f"It does use the channel (MARLA without messages: {nr:.4f} vs {mr:.4f}). " if mr < nr - 0.01 else (
            f"It gains nothing from the channel (MARLA without messages: {nr:.4f} vs {mr:.4f}): the actor did not "
            f"learn to use the messages. ")
    first = training_curves.get(marla_cells[0]["run_dir"], {})
    equivariant = first.get("actor") == "PERMUTATION_EQUIVARIANT"
    actor = "the permutation-equivariant actor" if equivariant else "the authors' MLP actor"
    start = "from scratch" if warm == "none" else f"from a warm start ({warm})"
    text += (f"These cells trained {actor} for {steps:,} agent-steps {start}; longer runs "
             f"from scratch, and what they reach against fusion and aif: docs/learning.md.")
    return text


def classical_only(w, sc, classical):
    """A scenario that trains nothing: its rules' best P at each cost."""
    tags = sorted(classical, key=lambda t: float(t[1:]))
    w(f"### {sc}\n")
    w("No team is trained on this scenario: its classical rules only.\n")
    w("| policy | " + " | ".join(f"c = {float(t[1:]):g}" for t in tags) + " |")
    w("|" + "---|" * (len(tags) + 1))
    kinds = [k for k in ("threshold", "fusion", "aif", "aif-echo", "pooled") if tags and k in classical[tags[0]]]
    for k in kinds:
        bests = [min(classical[t][k], key=lambda r: r["bayes_risk"]) for t in tags]
        w(f"| {k} (best P) | " + " | ".join(f"{b['bayes_risk']:.4f} (P={b['p']:g})" for b in bests) + " |")
    w("")


def report(out):
    with open(os.path.join(out, "results.json")) as f:
        res = json.load(f)
    cells = res["cells"]
    training_curves = load_curves(out, cells)
    # The suite's order, scenarios that train nothing included; older results name only the cells'.
    scenarios = [s["name"] for s in res.get("scenarios", [])] or list(dict.fromkeys(c["scenario"] for c in cells))
    lines = []
    w = lines.append
    m = res.get("machine", {})
    w(f"## Suite `{res['suite']}`\n")
    w(f"Made by `{res['command']}` on {m.get('host', '?')} ({m.get('cpu', '?')}, {m.get('cores', '?')} cores), then "
      f"`/usr/bin/python3 reports/report.py {out}`. Each cell: {res['agent_steps']:,} agent-steps "
      f"{'in process' if res['workers'] == 0 else 'with %d local workers' % res['workers']}, {res['seeds']} training seeds; every policy evaluated on the same "
      f"{res['eval_episodes']:,} held-out episodes (seed {res['eval_seed']}). ± is a 95% confidence interval across "
      f"training seeds (Student t); classical policies have no training seeds and are shown with their best P. "
      f"Training wall time, all {len(cells)} cells: {sum(c.get('train_wall_seconds', 0) for c in cells) / 60:.1f} min "
      f"(warm starts and evaluations not included).\n")
    if not res.get("complete", False):
        w("**This suite is incomplete: only the finished cells are shown.**\n")
    bits_lines, bits_fig = scheme_report.bits_section(res, mean_ci, save, plt, out)
    for line in bits_lines:
        w(line)
    if bits_fig:
        w(f"![Bayes risk against bits per message](figures/{os.path.basename(bits_fig[0])})\n")
    summary = []
    for sc in scenarios:
        sc_cells = [c for c in cells if c["scenario"] == sc]
        if not sc_cells:
            classical_only(w, sc, res["classical"].get(sc, {}))
            continue
        variants = list(dict.fromkeys(c["variant"] for c in sc_cells))
        costs = sorted({c["sampling_cost"] for c in sc_cells})
        classical = res["classical"][sc]
        cost_tags = {float(k[1:]): k for k in classical}
        by = defaultdict(list)
        for c in sc_cells:
            by[(c["variant"], c["sampling_cost"])].append(c)
        # The team's size: a single agent's risk is a team of one's (J = [0, 1]); K of them side
        # by side, never talking, are what compares with the team.
        team = max(len(c["eval"]["agents"]) for c in sc_cells)
        w(f"### {sc}\n")
        w(f"Scenario: `{sc_cells[0]['eval']['scenario']}` (shown for the first cell; the cost is each column's).\n")

        # Bayes risk vs cost.
        w("**Bayes risk vs sampling cost**\n")
        kinds = [k for k in ("threshold", "fusion", "aif", "aif-echo", "pooled") if k in classical[cost_tags[costs[0]]]]
        header = ["policy"] + [f"c = {c:g}" for c in costs]
        w("| " + " | ".join(header) + " |")
        w("|" + "---|" * len(header))
        risk = {}
        for v in variants:
            row = [LABELS.get(v, v)]
            for c in costs:
                mm, ci = mean_ci([x["eval"]["bayes_risk"] for x in by[(v, c)]])
                risk[(v, c)] = mm
                row.append(fmt(mm, ci))
            w("| " + " | ".join(row) + " |")
            if v == "single-agent":
                w("| " + " | ".join([f"{team} × single agent ({team} agents that never talk)"] +
                                    [fmt(team * risk[(v, c)]) for c in costs]) + " |")
        best_classical = {}
        for k in kinds:
            row = [f"{k} (best P)"]
            for c in costs:
                rows = classical[cost_tags[c]][k]
                b = min(rows, key=lambda r: r["bayes_risk"])
                best_classical[(k, c)] = b
                row.append(f"{b['bayes_risk']:.4f} (P={b['p']:g})")
            w("| " + " | ".join(row) + " |")
        w("")
        for line in scheme_report.paired_lines(variants, costs, by, lambda v: LABELS.get(v, v),
                                               scheme_report.play_text(res)):
            w(line)
        fig, ax = plt.subplots(figsize=(6, 4))
        for v in variants:
            scale = team if v == "single-agent" else 1
            ms = [mean_ci([scale * x["eval"]["bayes_risk"] for x in by[(v, c)]]) for c in costs]
            ax.errorbar(costs, [a for a, _ in ms], yerr=[0 if b != b else b for _, b in ms], marker="o",
                        capsize=3, label=(f"{team} × " if scale > 1 else "") + LABELS.get(v, v))
        for k in kinds:
            ax.plot(costs, [best_classical[(k, c)]["bayes_risk"] for c in costs], "--", marker="s",
                    label=f"{k} (best P)")
        ax.set_xscale("log")
        ax.set_xlabel("sampling cost c")
        ax.set_ylabel("Bayes risk")
        ax.set_title(f"{sc}: Bayes risk vs sampling cost")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        risk_fig = save(fig, out, f"{sc}-risk_vs_cost")

        # Error rate vs ASS (per agent).
        fig, ax = plt.subplots(figsize=(6, 4))
        curves = {}
        for v in variants:
            pts = []
            for c in costs:
                vals = [per_agent(x["eval"]) for x in by[(v, c)]]
                pts.append((sum(a for a, _ in vals) / len(vals), sum(e for _, e in vals) / len(vals)))
            curves[v] = pts
            ax.plot([a for a, _ in pts], [e for _, e in pts], marker="o", label=LABELS.get(v, v))
        for k in kinds:
            rows = classical[cost_tags[costs[0]]][k]  # a classical policy's behaviour does not depend on c
            pts = sorted(per_agent(r) for r in rows)
            ax.plot([a for a, _ in pts], [e for _, e in pts], "--", marker="s", label=f"{k} (P sweep)")
        ax.set_yscale("log")
        ax.set_xlabel("average sample size per agent")
        ax.set_ylabel("error rate per agent")
        ax.set_title(f"{sc}: error rate vs average sample size")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, which="both")
        error_fig = save(fig, out, f"{sc}-error_vs_ass")

        w("**Error rate and average sample size per agent (mean over agents and seeds)**\n")
        w("| policy | " + " | ".join(f"c = {c:g}: ASS / error" for c in costs) + " |")
        w("|" + "---|" * (len(costs) + 1))
        for v in variants:
            w("| " + LABELS.get(v, v) + " | " + " | ".join(f"{a:.2f} / {e:.4f}" for a, e in curves[v]) + " |")
        for k in kinds:
            rows = classical[cost_tags[costs[0]]][k]
            w(f"| {k}, P = " + ", ".join(f"{r['p']:g}" for r in rows) + " | " +
              "; ".join(f"{a:.2f} / {e:.4f}" for a, e in (per_agent(r) for r in rows)) + " |" + " |" * (len(costs) - 1))
        w("")

        # Claims.
        w("**The paper's claims, with these numbers**\n")
        if "marla-last-action" in curves and "single-agent" in curves:
            reductions = []
            for (a, e), c in zip(curves["marla-last-action"], costs):
                single = interpolate_ass(curves["single-agent"], e)
                if single:
                    reductions.append((c, 1 - a / single))
            if reductions:
                text = ", ".join(f"{100 * r:.0f}% at c = {c:g}" for c, r in reductions)
                mean_r = sum(r for _, r in reductions) / len(reductions)
                verdict = ("within" if 0.15 <= mean_r <= 0.20 else "above" if mean_r > 0.20 else "below")
                w(f"- Detection delay of MARLA with messages vs a single agent at equal error rate (single agent's "
                  f"ASS interpolated at MARLA's error rate, log scale): {text}; mean {100 * mean_r:.0f}%, {verdict} "
                  f"the paper's 15–20%.")
                summary.append((res["suite"], sc, "delay reduction vs single agent", f"{100 * mean_r:.0f}%"))
                if verdict != "within":
                    warm_starts = sorted({x["warm_start"].split(":")[0] for c in costs
                                          for x in by[("marla-last-action", c)] if x.get("warm_start")})
                    w("  - Why: " + delay_reason(classical[cost_tags[costs[0]]].get("fusion", []),
                                                 curves["single-agent"], mean_r, warm_starts))
            else:
                w("- Detection delay vs a single agent: the error rates do not overlap, so no equal-error comparison.")
        for c in costs:
            parts = [f"{LABELS.get(v, v)} {risk[(v, c)]:.4f}" for v in variants]
            w(f"- Bayes risk at c = {c:g}: " + "; ".join(parts) + ".")
        if "threshold" in kinds and "pooled" in kinds and "marla-last-action" in variants:
            for c in costs:
                th = best_classical[("threshold", c)]["bayes_risk"]
                po = best_classical[("pooled", c)]["bayes_risk"]
                best_kind = min((k for k in kinds if k != "pooled"), key=lambda k: best_classical[(k, c)]["bayes_risk"])
                best_row_c = best_classical[(best_kind, c)]
                best_cl = best_row_c["bayes_risk"]
                ma = risk[("marla-last-action", c)]
                gap = (th - ma) / (th - po) if th > po else float("nan")
                # The same fraction measured from the best decentralized classical policy, the
                # harder reference: 0% is level with it, 100% is the pooled bound.
                gap_best = (best_cl - ma) / (best_cl - po) if best_cl > po else float("nan")
                # "Beats" only beyond the evaluation noise: the two unpaired 95% half-widths combined
                # (the episodes are shared, so this is conservative; `marla eval --paired-with` is tighter).
                ma_ci = max(x["eval"]["bayes_risk_ci95"] for x in by[("marla-last-action", c)])
                noise = (ma_ci ** 2 + best_row_c["bayes_risk_ci95"] ** 2) ** 0.5
                if ma < best_cl - noise:
                    verdict = ", and beats every decentralized classical policy."
                elif ma <= best_cl + noise:
                    verdict = (f", level with the best decentralized classical policy ({ma - best_cl:+.4f}, within the "
                               f"evaluation's ±{noise:.4f} on {res['eval_episodes']:,} episodes).")
                else:
                    verdict = f", {ma - best_cl:+.4f} from the best decentralized classical policy."
                w(f"- c = {c:g}: MARLA with messages {ma:.4f}; best decentralized classical {best_cl:.4f}; "
                  f"pooled bound {po:.4f}. MARLA closes {100 * gap:.0f}% of the gap from the no-message threshold "
                  f"team ({th:.4f}) to pooled and {100 * gap_best:.0f}% of the gap from the best decentralized "
                  f"classical policy ({best_kind}:{best_row_c['p']:g}) to pooled" + verdict)
                summary.append((res["suite"], sc, f"gap closed at c = {c:g}: from threshold / from {best_kind}",
                                f"{100 * gap:.0f}% / {100 * gap_best:.0f}%"))
                if ma > best_cl + noise:
                    w("  - Why: " + gap_reason(training_curves, by[("marla-last-action", c)], by.get(("marla-none", c), []),
                                               best_row_c, best_kind, c))
        w("")

        # Training curves (the middle cost) and time to 95% of the final quality.
        c_mid = costs[len(costs) // 2]
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
        w(f"**Training: agent-steps and wall time until the training batches' Bayes risk (10-update average) is within "
          f"5% of its final level, c = {c_mid:g}** (training wall time excludes the warm start)\n")
        w("| variant | warm start | agent-steps | wall time | final training risk | runs |")
        w("|---|---|---|---|---|---|")
        for i, v in enumerate(variants):
            hits = []
            for x in by[(v, c_mid)]:
                rows = training_curves.get(x["run_dir"], {}).get("rows", [])
                if not rows:
                    continue
                sm = rolling([r["bayes_risk"] for r in rows])
                color = f"C{i}"
                ax1.plot([r["agent_steps"] for r in rows], sm, color=color, alpha=0.8,
                         label=LABELS.get(v, v) if x["seed"] == 1 else None)
                ax2.plot([r["wall_seconds"] for r in rows], sm, color=color, alpha=0.8,
                         label=LABELS.get(v, v) if x["seed"] == 1 else None)
                t = time_to_95(rows)
                if t:
                    hits.append(t)
            warm = ", ".join(sorted({x["warm_start"] or "none" for x in by[(v, c_mid)]}))
            if hits:
                s_m, _ = mean_ci([h[0] for h in hits])
                t_m, _ = mean_ci([h[1] for h in hits])
                f_m, _ = mean_ci([h[2] for h in hits])
                w(f"| {LABELS.get(v, v)} | {warm} | {s_m:,.0f} | {t_m:.1f} s | {f_m:.4f} | {len(hits)} |")
        for ax, xl in ((ax1, "agent-steps"), (ax2, "wall seconds (training)")):
            ax.set_xlabel(xl)
            ax.set_ylabel("Bayes risk of training batches (10-update avg)")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        fig.suptitle(f"{sc}: training curves, c = {c_mid:g} (one line per seed)")
        train_fig = save(fig, out, f"{sc}-training")
        w("")
        for title, paths in (("Bayes risk vs sampling cost", risk_fig), ("Error rate vs ASS", error_fig),
                             ("Training curves", train_fig)):
            w(f"![{sc}: {title}](figures/{os.path.basename(paths[0])})")
        w("")
    text = "\n".join(lines) + "\n"
    with open(os.path.join(out, "results.md"), "w") as f:
        f.write(f"# Results of `{res['suite']}`\n\nGenerated by reports/report.py from results.json; "
                "do not edit by hand.\n\n" + text)
    return text, summary


def main(argv):
    doc = None
    if "--doc" in argv:
        i = argv.index("--doc")
        doc = argv[i + 1]
        argv = argv[:i] + argv[i + 2:]
    if not argv:
        print(__doc__, file=sys.stderr)
        return 2
    parts, summaries = [], []
    for out in argv:
        text, summary = report(out)
        summaries += summary
        if doc:
            rel = os.path.relpath(out, os.path.dirname(os.path.abspath(doc)) or ".")
            parts.append(text.replace("](figures/", f"]({rel}/figures/"))
        print(f"report.py: wrote {os.path.join(out, 'results.md')} and {os.path.join(out, 'figures')}/")
    if doc:
        with open(doc, "w") as f:
            f.write("# MARLA results\n\nGenerated by `/usr/bin/python3 reports/report.py "
                    + " ".join(argv) + f" --doc {doc}` from the suites' results.json; do not edit by hand.\n\n")
            if summaries:
                f.write("| suite | scenario | measure | value |\n|---|---|---|---|\n")
                for s in summaries:
                    f.write("| " + " | ".join(s) + " |\n")
                f.write("\n")
            f.write("\n".join(parts))
        print(f"report.py: wrote {doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
