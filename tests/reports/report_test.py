#!/usr/bin/python3
"""Every suite kept in docs/results regenerates its report from the kept files alone: a copy of
results.json, suite.textproto and curves.json, given to reports/report.py under the
same relative path, gives the same results.md and figures, byte for byte. And no suite there
holds per-cell directories again (deploy/experiments/publish.sh leaves them out).
Usage: report_test.py SOURCE_DIR (exit 77 without matplotlib)"""
import filecmp
import pathlib
import shutil
import subprocess
import sys
import tempfile

try:
    import matplotlib  # noqa: F401
except ImportError:
    print("python3-matplotlib missing: skipped")
    sys.exit(77)

src = pathlib.Path(sys.argv[1]).resolve()
suites = sorted(p.parent for p in (src / "docs/results").glob("*/results.json"))
errors = [] if len(suites) >= 4 else [f"only {len(suites)} suites in docs/results"]
with tempfile.TemporaryDirectory(prefix="marla-report-") as tmp:
    tmp = pathlib.Path(tmp)
    for suite in suites:
        rel = suite.relative_to(src)
        for clutter in ("cells", "classical"):
            if (suite / clutter).exists():
                errors.append(f"{rel}/{clutter}/ is kept (publish.sh copies without it)")
        copy = tmp / rel
        copy.mkdir(parents=True)
        for name in ("results.json", "suite.textproto", "curves.json"):
            shutil.copy(suite / name, copy / name)
        run = subprocess.run([sys.executable, str(src / "reports/report.py"), str(rel)], cwd=tmp,
                             capture_output=True, text=True, timeout=120)
        if run.returncode != 0:
            errors.append(f"report.py {rel} failed:\n{run.stderr}")
            continue
        kept = ["results.md"] + [f"figures/{f.name}" for f in sorted((suite / "figures").iterdir())]
        made = ["results.md"] + [f"figures/{f.name}" for f in sorted((copy / "figures").iterdir())]
        if kept != made:
            errors.append(f"{rel}: report.py made {made}, docs/results keeps {kept}")
        for name in kept:
            if (copy / name).exists() and not filecmp.cmp(suite / name, copy / name, shallow=False):
                errors.append(f"{rel}/{name} differs when regenerated from the kept files")
for e in errors:
    print("FAIL:", e)
print(f"{len(suites)} suites regenerated" if not errors else f"{len(errors)} failures")
sys.exit(1 if errors else 0)
