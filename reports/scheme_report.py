"""What report.py says of trained teams against the rules, and of message schemes side by side.

- paired_lines: each seed of a variant against its scenario's best decentralized rule, paired
  episode by episode on the evaluation episodes (the cell's result.json "paired_with_best_rule",
  written by `marla experiment`), and in how many seeds the team beats the rule.
- bits_section: when the suite's scenarios differ in bits per message (one scenario per message
  scheme, e.g. deploy/experiments/message-bits.textproto), a table and a figure of Bayes risk
  against bits per message: each scheme's best decentralized rule, each team trained on it, and
  the pooled bound as a line.
Every number comes from results.json.
"""
from collections import defaultdict

# How a scheme's points are drawn: the family of its name, before any bits.
FAMILY_MARKERS = {"NONE": "v", "LAST_ACTION": "s", "QUANTIZED_EVIDENCE": "o", "LEARNED_SYMBOLS": "D"}


def paired_verdict(minus, ci):
    """'beats' / 'level' / 'behind': where the 95% interval of team - rule lies against zero."""
    if minus + ci < 0:
        return "beats"
    if minus - ci > 0:
        return "behind"
    return "level"


def play_text(res):
    """How the suite's teams chose their actions in its evaluation (results.json "eval_greedy"), and
    from which checkpoint ("eval_best_checkpoint")."""
    text = "the most likely action at each step (greedy)" if res.get("eval_greedy") else "its actions sampled"
    if res.get("eval_best_checkpoint"):
        text += ", from best.ckpt, the checkpoint its run's validation episodes chose"
    return text


def paired_lines(variants, costs, by, label, play):
    """Markdown lines: per variant and cost, each seed's paired difference and the count that beat."""
    rows = []
    for v in variants:
        cols = []
        for c in costs:
            seeds = sorted(by[(v, c)], key=lambda x: x["seed"])
            pairs = [(x["seed"], x.get("paired_with_best_rule")) for x in seeds]
            if not pairs or any(p is None for _, p in pairs):
                cols.append("")
                continue
            verdicts = [paired_verdict(p["minus"], p["minus_ci95"]) for _, p in pairs]
            rules = sorted({p["policy"] for _, p in pairs})
            cols.append("; ".join(f"seed {s}: {p['minus']:+.4f} ± {p['minus_ci95']:.4f} ({v})"
                                  for (s, p), v in zip(pairs, verdicts)) +
                        f" (vs {', '.join(rules)}; beats in {verdicts.count('beats')} of {len(pairs)})")
        if any(cols):
            rows.append("| " + label(v) + " | " + " | ".join(cols) + " |")
    if not rows:
        return []
    return (["**Each seed minus the best decentralized rule, paired on the evaluation episodes** (the final "
             f"checkpoint, {play}; 95% CI; negative: the team is better; \"beats\": the interval "
             "excludes zero)\n",
             "| policy | " + " | ".join(f"c = {c:g}" for c in costs) + " |",
             "|" + "---|" * (len(costs) + 1)] + rows + [""])


# Ties go to the simplest rule: under a scheme no rule reads, every kind plays as threshold does.
KIND_ORDER = ["threshold", "fusion", "aif", "aif-echo"]


def best_rule(rows_by_kind, decentralized=True):
    """The row with the lowest Bayes risk over every kind (decentralized ones only, or pooled's)."""
    kinds = sorted(rows_by_kind, key=lambda k: (KIND_ORDER.index(k) if k in KIND_ORDER else len(KIND_ORDER), k))
    rows = [r for k in kinds for r in rows_by_kind[k] if r.get("centralized", False) != decentralized]
    return min(rows, key=lambda r: r["bayes_risk"]) if rows else None


def bits_section(res, mean_ci, save, plt, out):
    """(markdown lines, figure paths) for the comparison of schemes; ([], None) when the suite has one."""
    scenarios = res.get("scenarios", [])
    if len({s["message_bits"] for s in scenarios}) < 2:
        return [], None
    classical = res["classical"]
    costs = sorted({float(tag[1:]) for s in scenarios for tag in classical.get(s["name"], {})})
    teams = defaultdict(list)  # (scenario, variant, cost) -> cells
    for c in res["cells"]:
        teams[(c["scenario"], c["variant"], c["sampling_cost"])].append(c)
    lines = ["### Bayes risk against bits per message\n",
             "One scenario per message scheme, on the same evaluation episodes. Rule: the scheme's best "
             f"decentralized classical rule (best kind and P). A team ({play_text(res)}): mean ± 95% CI over "
             "training seeds; paired: "
             "each seed minus its scheme's best rule, episode by episode. Gap closed: the share of the gap from "
             "fusion under LAST_ACTION (0%) to the pooled bound (100%).\n"]
    figure = plt.subplots(1, len(costs), figsize=(5.5 * len(costs), 4), squeeze=False)
    fig, axes = figure
    for ax, cost in zip(axes[0], costs):
        tag = next(t for s in scenarios for t in classical.get(s["name"], {}) if float(t[1:]) == cost)
        pooled = None
        fusion = None
        for s in scenarios:
            rows = classical.get(s["name"], {}).get(tag, {})
            p = best_rule(rows, decentralized=False)
            if p and (pooled is None or p["bayes_risk"] < pooled["bayes_risk"]):
                pooled = p
            if s["messages"] == "LAST_ACTION" and rows.get("fusion"):
                fusion = min(rows["fusion"], key=lambda r: r["bayes_risk"])["bayes_risk"]

        def gap(risk):
            if fusion is None or pooled is None or fusion <= pooled["bayes_risk"]:
                return ""
            return f"{(fusion - risk) / (fusion - pooled['bayes_risk']):.0%}"

        lines += [f"**c = {cost:g}**\n",
                  "| scheme | bits | policy | Bayes risk | paired, each seed minus the scheme's best rule | gap closed |",
                  "|---|---|---|---|---|---|"]
        points = defaultdict(list)  # family -> [(bits, risk, ci)] of the rules
        team_points = []
        for s in scenarios:
            rows = classical.get(s["name"], {}).get(tag, {})
            rule = best_rule(rows)
            family = s["messages"] + (", after the sample" if s.get("symbols_after_sample") else "")
            # Where no rule reads the scheme (NONE, and learned symbols too few to hold
            # fusion-code's code) its best rule plays as threshold, far behind fusion: the
            # scheme is no step along the gap between rules that read their peers, and neither
            # are its teams. Where one does, its rule and teams get their share.
            reads_peers = family != "NONE" and bool(rule) and not rule["policy"].startswith("threshold")
            if rule:
                points[family].append((s["message_bits"], rule["bayes_risk"], rule["bayes_risk_ci95"]))
                lines.append(f"| {s['name']} | {s['message_bits']} | `{rule['policy']}` (best rule) | "
                             f"{rule['bayes_risk']:.4f} ± {rule['bayes_risk_ci95']:.4f} | | "
                             f"{gap(rule['bayes_risk']) if reads_peers else ''} |")
            # The teams that play the scenario's own scheme with its team (not a variant that
            # changes the messages or keeps fewer agents).
            variants = list(dict.fromkeys(
                v for (sc, v, c), cells in teams.items() if sc == s["name"] and c == cost and
                all(x["eval"].get("message_bits") == s["message_bits"] and x.get("paired_with_best_rule")
                    for x in cells)))
            for v in variants:
                cells = sorted(teams[(s["name"], v, cost)], key=lambda x: x["seed"])
                m, ci = mean_ci([x["eval"]["bayes_risk"] for x in cells])
                paired = [x["paired_with_best_rule"] for x in cells]
                verdicts = [paired_verdict(p["minus"], p["minus_ci95"]) for p in paired]
                text = ("; ".join(f"{p['minus']:+.4f} ± {p['minus_ci95']:.4f} ({v})" for p, v in zip(paired, verdicts)) +
                        f" (beats in {verdicts.count('beats')} of {len(paired)})")
                shown = f"{m:.4f}" + (f" ± {ci:.4f}" if ci == ci else "")
                seeds = f"{len(cells)} seed" + ("s" if len(cells) > 1 else "")
                lines.append(f"| {s['name']} | {s['message_bits']} | {v} ({seeds}) | {shown} | {text} | "
                             f"{gap(m) if reads_peers else ''} |")
                team_points.append((s["message_bits"], m, 0 if ci != ci else ci, family))
        if pooled:
            lines.append(f"| pooled (no channel; the bound) | — | `{pooled['policy']}` | "
                         f"{pooled['bayes_risk']:.4f} ± {pooled['bayes_risk_ci95']:.4f} | | 100% |")
        lines.append("")
        for family, pts in points.items():
            pts.sort()
            ax.errorbar([b for b, _, _ in pts], [r for _, r, _ in pts], yerr=[e for _, _, e in pts],
                        marker=FAMILY_MARKERS.get(family, "o"), capsize=3, label=f"{family}, best rule")
        for family in dict.fromkeys(f for _, _, _, f in team_points):
            pts = sorted((b, r, e) for b, r, e, f in team_points if f == family)
            # Beside the rule's point at the same bits, not on it.
            ax.errorbar([b + 0.15 for b, _, _ in pts], [r for _, r, _ in pts], yerr=[e for _, _, e in pts],
                        marker="x", linestyle="none", capsize=3, label=f"{family}, trained team")
        if pooled:
            ax.axhline(pooled["bayes_risk"], color="gray", linestyle="--", label="pooled (bound)")
        ax.set_xlabel("bits per message")
        ax.set_ylabel("Bayes risk")
        ax.set_title(f"{res['suite']}, c = {cost:g}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    paths = save(fig, out, "bayes_risk_vs_bits")
    return lines, paths
