#!/usr/bin/env python3
"""VecEnv.step from Python: agent-steps per second with one thread, and with two threads each
stepping its own env. Where the module releases the GIL while C++ steps, two threads on two
cores step close to twice as fast; where it holds it, no faster than one.

    PYTHONPATH=build/python python3 bench/python_step_bench.py [--config C] [--envs E] [--seconds S]
"""
import argparse
import os
import threading
import time

import numpy as np

import marla


def run(env, deadline, counts, index):
    # Each agent takes its first legal action: process 0 until the horizon, then a stop.
    steps = 0
    result = env.reset()
    slots = result.legal.shape[0]
    while time.perf_counter() < deadline:
        result = env.step(np.argmax(result.legal, axis=1).astype(np.int32), None)
        steps += slots
    counts[index] = steps


def measure(config, threads, envs, seconds):
    made = [marla.VecEnv(config, num_envs=envs, seed=1 + i) for i in range(threads)]
    counts = [0] * threads
    deadline = time.perf_counter() + seconds
    workers = [threading.Thread(target=run, args=(made[i], deadline, counts, i))
               for i in range(threads)]
    start = time.perf_counter()
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    return sum(counts) / (time.perf_counter() - start)


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default=os.path.join(here, "..", "deploy", "configs", "independent.textproto"))
    parser.add_argument("--envs", type=int, default=256, help="environments per VecEnv (default 256)")
    parser.add_argument("--seconds", type=float, default=5.0, help="seconds per measurement (default 5)")
    args = parser.parse_args()
    config = marla.load_config(args.config)
    one = measure(config, 1, args.envs, args.seconds)
    two = measure(config, 2, args.envs, args.seconds)
    print(f"one thread:  {one / 1e6:.3f} M agent-steps/s")
    print(f"two threads: {two / 1e6:.3f} M agent-steps/s ({two / one:.2f}x one thread)")


if __name__ == "__main__":
    main()
