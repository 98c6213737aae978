#!/usr/bin/env python
"""``fieldkit import`` of this checkout against the same command of an earlier commit, alternated.

A change to the import is judged by pairs: on a shared virtual machine the same command's CPU time
moves by half within a minute, so two figures taken minutes apart tell nothing. This script

- extracts the earlier commit's ``fieldkit/`` with ``git archive`` into a temporary folder (nothing in the
  repository changes) and compiles its byte code once, as an installed tree has it;
- runs ``python -m fieldkit import RECORDING --out DIR`` of each tree as a new process (the same
  interpreter and site-packages; ``PYTHONPATH`` picks the tree), ``--pairs`` times, the order swapped on
  every pair, one warm-up run of each first (page cache);
- takes each run's wall and CPU time and peak RSS from ``wait4``;
- checks that both trees wrote the same files, byte for byte (``--no-compare`` to skip: a change that is
  meant to change the output);
- prints every pair, the medians and the median of the pairs' ratios (new over old: below 1 is faster).

Usage::

    python scripts/ab_import.py RECORDING [--rev HEAD~1] [--pairs 10]

``RECORDING`` is what ``fieldkit import`` takes (a ``.bag``, a rosbag2 folder, an ``.mcap``); the 1 GB
files of ``scripts/bench_import.py`` are the usual ones (``--dir`` there says where they are).
"""

from __future__ import annotations

import argparse
import filecmp
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def _env(tree: Path) -> dict[str, str]:
    """The environment of a run of ``tree``: its ``fieldkit`` first on the path, byte code cached."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = str(tree)
    return env


def check_tree(tree: Path) -> None:
    """Fail unless ``python -m fieldkit`` run as :func:`run` runs it imports the ``fieldkit`` of ``tree``."""
    where = subprocess.run([sys.executable, "-c", "import fieldkit; print(fieldkit.__file__)"], env=_env(tree),
                           cwd=tree, capture_output=True, text=True, check=True).stdout.strip()
    if not Path(where).resolve().is_relative_to(tree.resolve()):
        raise SystemExit(f"the run of {tree} would import {where}")


def run(tree: Path, recording: Path, out: Path) -> tuple[float, float, int]:
    """Wall s, CPU s and peak RSS (bytes) of one ``fieldkit import`` of ``tree`` into ``out`` (replaced)."""
    shutil.rmtree(out, ignore_errors=True)
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "fieldkit", "import", str(recording), "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=_env(tree), cwd=tree)
    _pid, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    if proc.stderr:
        proc.stderr.close()
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"the import of {tree} failed ({os.waitstatus_to_exitcode(status)}):\n{err[-2000:]}")
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss * 1024


def same_files(a: Path, b: Path) -> list[str]:
    """Names of the files that differ (or exist on one side only) between two import folders."""
    names = sorted({p.name for p in a.iterdir()} | {p.name for p in b.iterdir()})
    return [n for n in names if not ((a / n).is_file() and (b / n).is_file() and filecmp.cmp(a / n, b / n, shallow=False))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", type=Path)
    ap.add_argument("--rev", default="HEAD~1", help="the earlier commit (default HEAD~1)")
    ap.add_argument("--pairs", type=int, default=10)
    ap.add_argument("--no-compare", action="store_true", help="do not require byte-identical outputs")
    args = ap.parse_args()
    rev = subprocess.run(["git", "-C", str(HERE), "rev-parse", "--short", args.rev], capture_output=True,
                         text=True, check=True).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "old"
        old.mkdir()
        archive = subprocess.run(["git", "-C", str(HERE), "archive", rev, "fieldkit"], capture_output=True,
                                 check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(old)], input=archive, check=True)
        subprocess.run([sys.executable, "-m", "compileall", "-q", str(old / "fieldkit")], check=True)
        sides = {f"{rev}": old, "this checkout": HERE}
        outs = {label: Path(tmp) / f"out-{i}" for i, label in enumerate(sides)}
        for label, tree in sides.items():
            check_tree(tree)
            run(tree, args.recording, outs[label])  # warm-up: page cache, byte code
        if not args.no_compare:
            differ = same_files(*outs.values())
            if differ:
                raise SystemExit(f"the two trees wrote different files: {', '.join(differ)} (--no-compare to go on)")
            print(f"outputs byte-identical: {', '.join(sorted(p.name for p in outs['this checkout'].iterdir()))}")
        got: dict[str, list[tuple[float, float, int]]] = {k: [] for k in sides}
        print(f"{'pair':>4s}  {'side':14s} {'wall s':>7s} {'CPU s':>6s} {'RSS MiB':>8s}  load")
        for p in range(args.pairs):
            order = list(sides.items()) if p % 2 == 0 else list(reversed(sides.items()))
            for label, tree in order:
                r = run(tree, args.recording, outs[label])
                got[label].append(r)
                print(f"{p + 1:4d}  {label:14s} {r[0]:7.3f} {r[1]:6.3f} {r[2] / 2**20:8.0f}  {os.getloadavg()[0]:.1f}",
                      flush=True)
        (old_label, o), (new_label, n) = got.items()
        print(f"\nmedians: {old_label} {statistics.median(r[0] for r in o):.3f} s wall, "
              f"{statistics.median(r[1] for r in o):.3f} s CPU, {statistics.median(r[2] for r in o) / 2**20:.0f} MiB; "
              f"this checkout {statistics.median(r[0] for r in n):.3f} s, {statistics.median(r[1] for r in n):.3f} s, "
              f"{statistics.median(r[2] for r in n) / 2**20:.0f} MiB")
        print(f"this checkout / {old_label}, median of the {args.pairs} pairs: "
              f"wall {statistics.median(b[0] / a[0] for a, b in zip(o, n)):.3f}, "
              f"CPU {statistics.median(b[1] / a[1] for a, b in zip(o, n)):.3f}")


if __name__ == "__main__":
    main()
