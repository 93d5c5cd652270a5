#!/usr/bin/env python3
"""Pairs policies that `marla eval --episode-risks` played on the same episodes in other configs.

    deploy/experiments/pair_episodes.py A.csv:COLUMN B.csv:COLUMN [C.csv:COLUMN ...]

Each argument names one column of a CSV that `marla eval --episode-risks` wrote (a row per
episode, a column per policy). Runs with the same --seed and --episodes play the same anomalies
and noise streams under every message scheme, so a team trained on one scheme can be paired with
a rule on another. Prints each column's mean Bayes risk, then every later column's difference
from the first, episode by episode, with its 95% half-width (normal approximation). A column
missing, a file of another number of episodes, or a value that is not a finite number is refused
naming it, with exit status 2.
"""
import csv
import math
import sys


def paired(a, b):
    """Mean and 95% half-width of a - b, episode by episode."""
    d = [x - y for x, y in zip(a, b)]
    n = len(d)
    mean = sum(d) / n
    var = sum((x - mean) ** 2 for x in d) / (n - 1) if n > 1 else 0.0
    return mean, 1.96 * math.sqrt(var / n)


def read_column(argument):
    at = argument.find(".csv:")  # policy names hold colons; the file name ends at ".csv"
    if at < 1 or at + 5 == len(argument):
        raise ValueError(f"{argument}: expected FILE.csv:COLUMN")
    path, column = argument[:at + 4], argument[at + 5:]
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows or column not in rows[0]:
        have = ", ".join(rows[0][1:]) if rows else "nothing"
        raise ValueError(f"{path}: no column '{column}' (it has {have})")
    i = rows[0].index(column)
    values = []
    for line, row in enumerate(rows[1:], start=2):
        try:
            value = float(row[i])
        except (IndexError, ValueError):
            raise ValueError(f"{path}:{line}: '{column}' is not a number")
        if not math.isfinite(value):
            raise ValueError(f"{path}:{line}: '{column}' is {row[i]}")
        values.append(value)
    if not values:
        raise ValueError(f"{path}: no episodes")
    return values


def main(argv):
    if len(argv) < 2 or any(a in ("-h", "--help") for a in argv):
        print(__doc__.strip())
        return 0 if argv else 2
    try:
        columns = [(a, read_column(a)) for a in argv]
        n = len(columns[0][1])
        for name, values in columns[1:]:
            if len(values) != n:
                raise ValueError(f"{name}: {len(values)} episodes, {argv[0]} has {n}")
    except (OSError, ValueError) as e:
        print(f"pair_episodes: {e}", file=sys.stderr)
        return 2
    base_name, base = columns[0]
    for name, values in columns:
        print(f"{name}: {sum(values) / n:.4f} over {n} episodes")
    for name, values in columns[1:]:
        mean, ci = paired(values, base)
        print(f"{name} minus {base_name}: {mean:+.4f} ± {ci:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
