#!/usr/bin/python3
"""The deployed team against message loss, beside the simulator on the same episodes.

Usage: deployed_loss.py --config C --out DIR [--policy NAME=SPEC ...] [options]

For each --loss value and policy: starts marla-field (--episodes episodes of --seed) and one
marla-agent per agent on loopback, each agent discarding every peer message that arrives with
probability L (--drop-incoming L, seeded; the policies are built for env.channel.loss = L, as in
the simulator), and reads the field's per-episode results. Then `marla eval --channel-loss L`
plays the same episodes in the simulator (whose losses come from streams of their own, so the two
runs share every sample but not which messages are lost). Writes DIR/deployed-<NAME>-<L>.csv (the
field's results, skipped when present, so a rerun only redoes what is missing),
DIR/simulated-<L>.json and DIR/results.md: both Bayes risks and their difference with a 95% CI
(unpaired: conservative, since the runs share their samples).
"""
import argparse
import csv
import json
import math
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
BIN = os.path.join(HERE, "..", "..", "build", "bin")


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True, help="experiment config (protobuf text)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--policy", action="append", default=[], help="NAME=SPEC or SPEC; repeat (default fusion:0.9)")
    p.add_argument("--loss", default="0,0.01,0.05,0.2,0.5", help="comma-separated loss probabilities")
    p.add_argument("--episodes", type=int, default=2000)
    p.add_argument("--seed", type=int, default=1001)
    p.add_argument("--agents", type=int, default=2, help="K of the config")
    p.add_argument("--port", type=int, default=5591, help="the field's loopback port")
    p.add_argument("--bin", default=BIN, help="directory of marla, marla-field and marla-agent")
    return p.parse_args(argv)


def mean_ci(values):
    n = len(values)
    m = sum(values) / n
    var = sum((v - m) ** 2 for v in values) / (n - 1)
    return m, 1.96 * math.sqrt(var / n)


def run_deployed(a, name, spec, loss, path):
    field_ep = "tcp://127.0.0.1:%d" % a.port
    common = ["--config", a.config, "--seed", str(a.seed), "--channel-loss", str(loss)]
    log = open(path + ".log", "w")
    start = time.time()
    field = subprocess.Popen([os.path.join(a.bin, "marla-field"), *common, "--episodes", str(a.episodes),
                              "--bind", field_ep, "--results", path + ".part"], stdout=log, stderr=log)
    agents = [subprocess.Popen([os.path.join(a.bin, "marla-agent"), *common, "--agent", str(k), "--field", field_ep,
                                "--policy", spec, "--drop-incoming", str(loss)], stdout=log, stderr=log)
              for k in range(a.agents)]
    rc = field.wait()
    for p in agents:
        p.wait(timeout=60)
    if rc != 0 or any(p.returncode != 0 for p in agents):
        sys.exit("deployed_loss: %s at loss %s failed (see %s.log)" % (name, loss, path))
    os.replace(path + ".part", path)
    print("deployed %s at loss %s: %d episodes in %.0f s" % (name, loss, a.episodes, time.time() - start), flush=True)


def main(argv):
    a = parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    policies = []
    for text in a.policy or ["fusion:0.9"]:
        name, _, spec = text.partition("=") if "=" in text else (text, "", text)
        policies.append((name, spec))
    rows = []
    for loss in [float(x) for x in a.loss.split(",")]:
        sim_path = os.path.join(a.out, "simulated-%g.json" % loss)
        if not os.path.exists(sim_path):
            subprocess.run([os.path.join(a.bin, "marla"), "eval", "--config", a.config, "--seed", str(a.seed),
                            "--episodes", str(a.episodes), "--channel-loss", str(loss), "--json", sim_path + ".part",
                            "--sweep", ",".join(s for _, s in policies)], check=True, capture_output=True)
            os.replace(sim_path + ".part", sim_path)
        simulated = {r["policy"]: r for r in json.load(open(sim_path))["sweep"]}
        for name, spec in policies:
            path = os.path.join(a.out, "deployed-%s-%g.csv" % (name, loss))
            if not os.path.exists(path):
                run_deployed(a, name, spec, loss, path)
            with open(path) as f:
                risks = [float(r["bayes_risk"]) for r in csv.DictReader(f)]
            dm, dci = mean_ci(risks)
            sm, sci = simulated[spec]["bayes_risk"], simulated[spec]["bayes_risk_ci95"]
            rows.append((loss, name, sm, sci, dm, dci, dm - sm, math.hypot(dci, sci)))
    with open(os.path.join(a.out, "results.md"), "w") as f:
        f.write("# The deployed team against message loss\n\n")
        f.write("`deploy/experiments/deployed_loss.py %s`: %d episodes of seed %d per point, marla-field and %d "
                "marla-agent processes on loopback, each agent discarding arriving peer messages with probability "
                "`loss` (`--drop-incoming`); beside `marla eval --channel-loss` on the same episodes.\n\n"
                % (" ".join(argv), a.episodes, a.seed, a.agents))
        f.write("| loss | policy | simulated | deployed | deployed − simulated (unpaired 95% CI) |\n|---|---|---|---|---|\n")
        for loss, name, sm, sci, dm, dci, d, dcid in rows:
            f.write("| %g | %s | %.4f ± %.4f | %.4f ± %.4f | %+.4f ± %.4f |\n" % (loss, name, sm, sci, dm, dci, d, dcid))
    print(open(os.path.join(a.out, "results.md")).read())


if __name__ == "__main__":
    main(sys.argv[1:])
