#!/usr/bin/env python3
"""The room map of ARCHITECTURE.md against the includes of the tree.

Reads the table under "## The rooms" (room, library, job, may include) and every tracked .cc
and .h file of each room: an include of another room's header ("room/file.h", or a generated
"marla/x.pb.h", which is proto/'s) must be one its row allows. Exits 1 naming each include the
map forbids, and each room directory with C++ files that the map leaves out.

    python3 tests/deploy/check_rooms.py SOURCE_DIR
"""
import os
import re
import subprocess
import sys


def read_map(text):
    section = text.split("## The rooms", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and not line.startswith("| room")]
    order, allowed = [], {}
    for line in rows:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        room = cells[0].rstrip("/")
        if not room or set(room) <= {"-"}:
            continue
        may = cells[3]
        allowed[room] = set(order) if may == "every room above it" else set(may.split())
        order.append(room)
    return order, allowed


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else "."
    with open(os.path.join(root, "ARCHITECTURE.md")) as f:
        order, allowed = read_map(f.read())
    files = subprocess.run(["git", "ls-files", "*.cc", "*.h"], cwd=root, capture_output=True, text=True,
                           check=True).stdout.split()
    problems = []
    for room in sorted({f.split("/")[0] for f in files if "/" in f} - {"tests", "bench"} - set(allowed)):
        problems.append(f"{room}/: C++ code in a room ARCHITECTURE.md does not map")
    for path in files:
        room = path.split("/")[0]
        if room not in allowed:
            continue
        with open(os.path.join(root, path), encoding="utf-8") as f:
            for number, line in enumerate(f, 1):
                m = re.match(r'#include "([a-z_]+)/', line)
                if not m:
                    continue
                target = "proto" if m.group(1) == "marla" else m.group(1)
                if target == room or target in allowed[room]:
                    continue
                for_target = "" if target in allowed else " (a room the map does not list)"
                problems.append(f"{path}:{number}: includes {target}/{for_target}, which {room}/ may not")
    for p in problems:
        print(p)
    if problems:
        print(f"check_rooms: {len(problems)} include(s) against the room map of ARCHITECTURE.md", file=sys.stderr)
        return 1
    print(f"check_rooms: {len(order)} rooms, every include as ARCHITECTURE.md's map allows")
    return 0


if __name__ == "__main__":
    sys.exit(main())
