"""VecEnv.step from Python next to the C++ figure of build/bin/env_bench, in one run.

    PYTHONPATH=build/python /usr/bin/python3 deploy/examples/bench_vec_env.py [--envs 1024] [--seconds 3]

The scenario is env_bench's: M = 10, K = 2 independent, messages NONE, threshold:0.99, slots
restarting at once, so every agent slot does one agent-step per step. Printed, in agent-steps/s:
  C++ BM_StepThreshold/N   policy Act + VecEnv::Step (Google Benchmark, one core)
  C++ BM_WriteObservations what writing the observations alone costs (LAST_ACTION spec)
  Python act+step          policy.act(env) + env.step(actions, declarations), which also writes
                           observations, global states and legal masks into numpy each step
  Python step              env.step with fixed actions (no policy), the same writes
"""

import argparse
import json
import os
import subprocess
import time

import numpy as np

import marla

HERE = os.path.dirname(os.path.abspath(__file__))


def cpp_figures(bin_dir, envs, seconds):
    filt = f"BM_StepThreshold/{envs}$|BM_WriteObservations/1024$"
    out = subprocess.run([os.path.join(bin_dir, "env_bench"), f"--benchmark_filter={filt}",
                          f"--benchmark_min_time={seconds}", "--benchmark_format=json"],
                         check=True, capture_output=True, text=True).stdout
    return {b["name"]: b["items_per_second"] for b in json.loads(out)["benchmarks"]}


def timed(fn, seconds):
    fn()  # warm up
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(50):
            fn()
        steps += 50
    return steps, time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", type=int, default=1024)
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--bin-dir", default=os.path.join(HERE, "..", "..", "build", "bin"))
    args = parser.parse_args()

    cfg = marla.load_config("env { num_processes: 10 messages: NONE }")
    env = marla.VecEnv(cfg, args.envs, seed=1)
    pol = marla.policy("threshold:0.99", cfg, seed=1)
    env.reset()
    slots = env.num_slots

    def act_step():
        env.step(*pol.act(env))

    # Fixed actions: every agent samples process 0 (past the horizon a sample is a stop).
    zeros = np.zeros(slots, dtype=np.int32)

    def step_only():
        env.step(zeros)

    n1, t1 = timed(act_step, args.seconds)
    env.reset()
    n2, t2 = timed(step_only, args.seconds)
    cpp = cpp_figures(args.bin_dir, args.envs, args.seconds)

    print(f"scenario: {cfg.describe()}, {args.envs} envs ({slots} agent slots)")
    for name, value in cpp.items():
        print(f"  C++ {name:<28} {value:12.3e} agent-steps/s")
    print(f"  Python act+step{'':<16} {n1 * slots / t1:12.3e} agent-steps/s ({1e6 * t1 / n1:.0f} us per step)")
    print(f"  Python step{'':<20} {n2 * slots / t2:12.3e} agent-steps/s ({1e6 * t2 / n2:.0f} us per step)")


if __name__ == "__main__":
    main()
