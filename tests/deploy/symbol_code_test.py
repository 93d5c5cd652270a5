#!/usr/bin/python3
"""deploy/experiments/symbol_code.py on a tiny LEARNED_SYMBOLS team (M = 3, 2 bits: symbols 0-2
name a process, 3 names none): its counts of each symbol sent, and its shares of steps that name
the process sampled, equal those counted here from the team's own actions on the same episodes
(another batch width), where the env's record of each symbol sent (VecEnv.message_symbols, while
the episode goes on) is the symbol read from the action; a config without learned symbols is
refused.
Usage: symbol_code_test.py SOURCE_DIR BIN_DIR (the marla module on PYTHONPATH)"""
import json
import pathlib
import subprocess
import sys
import tempfile

import numpy as np

import marla

src, bin_dir = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
script = src / "deploy/experiments/symbol_code.py"
errors = []
with tempfile.TemporaryDirectory(prefix="marla-symbol-code-") as tmp:
    tmp = pathlib.Path(tmp)
    config = tmp / "config.textproto"
    config.write_text("env { num_processes: 3 sampling_cost: 0.02 messages: LEARNED_SYMBOLS symbol_bits: 2 "
                      "declaration: LEARNED agent { } agent { } } ppo { orthogonal_init: false }\n")
    run = tmp / "run"
    subprocess.run([str(bin_dir / "marla"), "train", "--config", str(config), "--workers", "0", "--steps", "3000",
                    "--eval-episodes", "0", "--run-dir", str(run)], check=True, stdout=subprocess.DEVNULL,
                   timeout=120)
    out = tmp / "code.json"
    done = subprocess.run([sys.executable, str(script), "--config", str(config), "--checkpoint", str(run),
                           "--episodes", "300", "--seed", "7", "--json", str(out)], capture_output=True, text=True,
                          timeout=120)
    if done.returncode != 0:
        sys.exit(f"symbol_code.py failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")
    code = json.loads(out.read_text())
    if "| 0–2 (kind 0: about process i) |" not in done.stdout:
        errors.append("the table has no line for the symbols about a process:\n" + done.stdout)
    if (code["symbols"], code["kinds"], code["processes"]) != (4, 1, 3):
        errors.append(f"symbols, kinds, processes: {code['symbols']}, {code['kinds']}, {code['processes']}")
    # The same team on the same episodes, its symbols read from its actions.
    cfg = marla.load_config(str(config))
    team = marla.policy("checkpoint:" + str(run), cfg, seed=7, greedy=True)
    env = marla.VecEnv(cfg, 37, seed=7, max_episodes=300)  # another batch width: the same episodes
    base = cfg.num_actions // 4
    count, samples, named = np.zeros(4, int), np.zeros(4, int), np.zeros(4, int)
    result = env.reset()
    while env.any_live:
        active = result.active.copy()
        actions, declarations = team.act(env)
        actions = np.asarray(actions).copy()
        result = env.step(actions, declarations)
        recorded = env.message_symbols()
        for s in np.nonzero(active)[0]:
            symbol, action = divmod(int(actions[s]), base)
            if result.active[s] and not result.dones[s // 2] and recorded[s] != symbol:
                errors.append(f"slot {s}: the env recorded symbol {recorded[s]}, the action {actions[s]} holds {symbol}")
            count[symbol] += 1
            if action < 3:
                samples[symbol] += 1
                named[symbol] += action == symbol
    got = [r["sent"] for r in code["rows"]]
    if got != count.tolist():
        errors.append(f"symbols sent: the script counted {got}, the actions say {count.tolist()}")
    if code["steps"] != int(count.sum()):
        errors.append(f"steps: {code['steps']} against {count.sum()}")
    if len(set(np.nonzero(count)[0])) < 2:
        errors.append(f"the team sent one symbol only ({count.tolist()}): the test cannot tell symbols apart")
    for symbol in range(3):
        want = named[symbol] / samples[symbol] if samples[symbol] else None
        have = code["rows"][symbol]["samples_named"]
        if (want is None) != (have is None) or (want is not None and abs(want - have) > 1e-12):
            errors.append(f"symbol {symbol}: names the process sampled {have}, the actions say {want}")
    if "samples_named" in code["rows"][3]:
        errors.append("symbol 3 names no process, but has a share that names one")
    # A config whose agents send no code of their own.
    plain = tmp / "plain.textproto"
    plain.write_text("env { num_processes: 3 agent { } agent { } }\n")
    refused = subprocess.run([sys.executable, str(script), "--config", str(plain), "--checkpoint", str(run)],
                             capture_output=True, text=True, timeout=60)
    if refused.returncode == 0 or "not LEARNED_SYMBOLS" not in refused.stderr:
        errors.append(f"a LAST_ACTION config was not refused: rc {refused.returncode}, {refused.stderr}")
if errors:
    sys.exit("symbol_code: " + "\n".join(errors))
print("symbol_code: the counts of each symbol and its named process are the team's own")
