#!/usr/bin/python3
"""What each symbol of a learned code says (env.messages: LEARNED_SYMBOLS).

Plays a trained team on held-out episodes and, for every symbol its agents sent, prints how
often it was sent, the sender's top posterior when it sent it, how often it went with a stop,
and, for a symbol that names a process (r * M + i with r < R, ppo.symbols_name_processes), how
often process i was the one the sender sampled in that step and how often it was the sender's
most likely anomaly. A symbol is read from the action it was sent with (symbol * base actions +
the sampling or stopping action).

Usage:
  PYTHONPATH=build/python deploy/experiments/symbol_code.py --config CONFIG --checkpoint CKPT \\
      [--episodes 2000] [--seed 4242] [--sampled] [--json FILE]
"""
import argparse
import json
import sys

import numpy as np

try:
    import marla
except ImportError:
    sys.exit("symbol_code.py: cannot import marla; run it with PYTHONPATH=build/python")


def symbol_code(config, checkpoint, episodes, seed, greedy):
    """{"symbols", "processes", "kinds", "steps", "rows": [per symbol]} for the team on `episodes` of `seed`."""
    cfg = marla.load_config(config)
    if cfg.messages != "LEARNED_SYMBOLS":
        raise ValueError(f"{config}: messages is {cfg.messages}, not LEARNED_SYMBOLS: there is no code to read")
    team = marla.policy("checkpoint:" + checkpoint, cfg, seed=seed, greedy=greedy)
    env = marla.VecEnv(cfg, min(256, episodes), seed=seed, max_episodes=episodes)
    m, symbols = env.num_processes, 1 << cfg.message_bits
    base = env.num_actions // symbols
    # The equivariant actors name processes unless the config turns it off (ppo.symbols_name_processes).
    text = cfg.text.splitlines()
    naming = "  actor: MLP" not in text and "  symbols_name_processes: false" not in text
    kinds = (symbols - 1) // m if naming else 0
    count = np.zeros(symbols, np.int64)
    top_sum = np.zeros(symbols)
    stops = np.zeros(symbols, np.int64)
    sampled_named = np.zeros(symbols, np.int64)
    sampling = np.zeros(symbols, np.int64)
    top_named = np.zeros(symbols, np.int64)
    result = env.reset()
    while env.any_live:
        posterior = env.observations[:, :m].copy()
        active = result.active.copy()
        actions, declarations = team.act(env)
        # An action is symbol * base + base action: the symbol is sent with it, a stop's too.
        sent, base_action = np.divmod(np.asarray(actions), base)
        result = env.step(actions, declarations)
        for s in np.nonzero(active)[0]:
            symbol = int(sent[s])
            count[symbol] += 1
            top_sum[symbol] += posterior[s].max()
            samples = base_action[s] < m
            stops[symbol] += not samples
            if symbol < kinds * m:
                named = symbol % m
                sampling[symbol] += samples
                sampled_named[symbol] += samples and base_action[s] == named
                top_named[symbol] += int(np.argmax(posterior[s])) == named
    steps = int(count.sum())
    rows = []
    for symbol in range(symbols):
        n = int(count[symbol])
        row = {"symbol": symbol, "sent": n, "share": n / steps if steps else 0.0,
               "top_posterior": top_sum[symbol] / n if n else None, "stop_share": stops[symbol] / n if n else None}
        if symbol < kinds * m:
            row.update({"process": symbol % m, "kind": symbol // m,
                        "samples_named": sampled_named[symbol] / sampling[symbol] if sampling[symbol] else None,
                        "top_is_named": top_named[symbol] / n if n else None})
        rows.append(row)
    return {"symbols": symbols, "processes": m, "kinds": kinds, "steps": steps, "episodes": episodes, "seed": seed,
            "greedy": greedy, "rows": rows}


def table(code):
    """Markdown: one line per kind of symbol about a process (summed over the processes) and per other symbol."""
    def share(x):
        return "" if x is None else f"{x:.3f}"
    lines = [f"{code['steps']} agent-steps over {code['episodes']} episodes of seed {code['seed']} "
             f"({'greedy' if code['greedy'] else 'sampled'}); {code['symbols']} symbols, {code['kinds']} kinds "
             f"about each of {code['processes']} processes\n",
             "| symbols | sent (share of steps) | sender's top posterior | with a stop | names the process sampled "
             "| names the sender's most likely anomaly |",
             "|---|---|---|---|---|---|"]
    m = code["processes"]
    for kind in range(code["kinds"]):
        group = [r for r in code["rows"] if r.get("kind") == kind]
        n = sum(r["sent"] for r in group)
        if n == 0:
            lines.append(f"| {kind * m}–{kind * m + m - 1} (kind {kind}: about process i) | 0 | | | | |")
            continue
        mean = lambda key: sum(r[key] * r["sent"] for r in group if r[key] is not None) / n
        sampled = [r for r in group if r["samples_named"] is not None]
        samp_n = sum(r["sent"] * (1 - r["stop_share"]) for r in sampled)
        samples_named = sum(r["samples_named"] * r["sent"] * (1 - r["stop_share"]) for r in sampled) / samp_n \
            if samp_n else None
        lines.append(f"| {kind * m}–{kind * m + m - 1} (kind {kind}: about process i) | {n / code['steps']:.3f} "
                     f"| {mean('top_posterior'):.3f} | {mean('stop_share'):.3f} | {share(samples_named)} "
                     f"| {mean('top_is_named'):.3f} |")
    for r in code["rows"][code["kinds"] * m:]:
        lines.append(f"| {r['symbol']} | {r['share']:.3f} | {share(r['top_posterior'])} | {share(r['stop_share'])} "
                     "| | |")
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", required=True, help="the team's config (its run directory's config.textproto)")
    parser.add_argument("--checkpoint", required=True, help="a checkpoint file or run directory")
    parser.add_argument("--episodes", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=4242, help="held-out episodes: not the training seed")
    parser.add_argument("--sampled", action="store_true", help="sample the team's actions (default: greedy)")
    parser.add_argument("--json", help="also write the counts here")
    args = parser.parse_args()
    if args.episodes < 1:
        sys.exit(f"symbol_code.py: --episodes {args.episodes}: must be at least 1")
    try:
        code = symbol_code(args.config, args.checkpoint, args.episodes, args.seed, not args.sampled)
    except ValueError as e:
        sys.exit(f"symbol_code.py: {e}")
    print(table(code))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(code, f, indent=1)


if __name__ == "__main__":
    main()
