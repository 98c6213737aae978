"""One summary table over the benchmarks: ``make bench`` runs ``python scripts/summary_table.py``.

Each ``scripts/bench_*.py`` prints its own tables and, for each headline
figure, one machine-readable line made by :func:`emit`: the figure, its
baseline measured in the same run, the ratio and the target. This script
runs every benchmark in turn (each in its own process, its output passed
through as it comes), collects those lines and ends with one table::

    benchmark                         figure        baseline (same run)           ratio   target
    CBF-filtered step (RTI + filter)  0.118 ms      RTI step 0.101 ms             1.17x   <= 1.3x

A benchmark that fails is named below the table and the exit status is 1.
Usage::

    python scripts/summary_table.py [bench_controllers bench_demo ...]   # default: every scripts/bench_*.py
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

MARK = "BENCH-SUMMARY "


def emit(name: str, figure: str, baseline: str, ratio: float | None, target: str) -> None:
    """Print one summary line (read by :func:`main`); ``ratio`` is figure-over-baseline or its inverse,
    whichever the benchmark's target is stated in."""
    print(MARK + json.dumps({"benchmark": name, "figure": figure, "baseline": baseline,
                             "ratio": None if ratio is None else round(float(ratio), 2), "target": target}),
          flush=True)


def _run(script: Path) -> tuple[int, list[dict]]:
    rows = []
    with subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True, bufsize=1) as proc:
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.startswith(MARK):
                rows.append(json.loads(line[len(MARK):]))
            else:
                print(line, end="", flush=True)
    return proc.returncode, rows


def table(rows: list[dict]) -> str:
    """The summary table of ``rows`` (dicts made by :func:`emit`)."""
    head = ("benchmark", "figure", "baseline (same run)", "ratio", "target")
    cells = [head] + [(r["benchmark"], r["figure"], r["baseline"], "-" if r["ratio"] is None else f"{r['ratio']:g}x",
                       r["target"]) for r in rows]
    widths = [max(len(c[i]) for c in cells) for i in range(len(head))]
    lines = ["  ".join(c[i].ljust(widths[i]) for i in range(len(head))).rstrip() for c in cells]
    lines.insert(1, "-" * len(lines[0]))
    return "\n".join(lines)


def main() -> int:
    here = Path(__file__).resolve().parent
    names = sys.argv[1:]
    scripts = [here / f"{n.removesuffix('.py')}.py" for n in names] if names else sorted(here.glob("bench_*.py"))
    rows, failed = [], []
    for script in scripts:
        print(f"== {script.relative_to(here.parent)}", flush=True)
        code, got = _run(script)
        rows += got
        if code != 0:
            failed.append(f"{script.name} (exit {code})")
    print("\n== summary: each figure with its baseline measured in the same run")
    print(table(rows))
    if failed:
        print("failed: " + ", ".join(failed))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
