#!/bin/sh
# Usage: deploy/experiments/publish.sh SRC DEST
#
# Copies what a reader of a `marla experiment --out SRC` suite needs, and what regenerates its
# report, to DEST (e.g. docs/results/<suite>): results.json, suite.textproto and curves.json (the
# cells' training curves, which report.py writes from SRC's run directories), then makes DEST's
# results.md and figures/ with report.py, so the report names DEST. The per-cell directories
# (configs, run directories, result.json) stay in SRC.
set -eu
[ $# -eq 2 ] || { echo "usage: $0 SRC DEST" >&2; exit 2; }
src=$1 dest=$2
report="$(dirname "$0")/../../reports/report.py"
[ -f "$src/results.json" ] || { echo "$0: $src/results.json: not a marla experiment output" >&2; exit 1; }
/usr/bin/python3 "$report" "$src" >/dev/null  # writes (or refreshes) $src/curves.json
mkdir -p "$dest"
cp "$src/results.json" "$src/suite.textproto" "$src/curves.json" "$dest/"
/usr/bin/python3 "$report" "$dest"
