"""Benchmark of ``fieldkit demo``: the whole command with an empty code cache and warm, stage by stage.

Each run is the real command, ``fieldkit demo --out DIR --json``, as a new
process with ``FIELDKIT_CACHE_DIR`` pointing at a temporary code cache: the
first run finds it empty (every casadi function generated and compiled by
gcc), the next ones warm (``--repeat``, default 1). Each warm run is paired
with one of ``fieldkit demo --workers 1`` (everything in one process, one
piece after the other: the baseline, in the same run), alternated, and the
ratio is the median of the pairs' ratios. Around the command the
child process times two library calls the demo makes inside its own stages,
in the demo's own process: the twin calibration (inside *replay*; with a
helper, what is left of it here: its true runs ran beside the replay) and the
``.rrd`` writer (inside *report*; 0 when the helper wrote it). Stages printed:
inspect, import, identify, replay (without the calibration), calibration,
report (without the ``.rrd``), ``.rrd``, and the whole command's wall time
(with Python's start-up and imports); CPU is that of the command and its
helper. When the demo reports a stage itself (its ``timings_s``), that figure
is used.

With ``--precompile`` it also times ``fieldkit compile`` on another empty
code cache (the step ``make venv`` runs: every library the demo loads, several
compilers at once) and one demo after it, which must compile nothing: the
make path of a fresh clone (issue 18: ``make demo`` <= 30 s after installation).

Target (issue 20): the warm demo <= 15 s, calibration included. Usage::

    python scripts/bench_demo.py [--repeat 1] [--recordings recordings] [--precompile]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from summary_table import emit

ROOT = Path(__file__).resolve().parents[1]
MARK = "BENCH-DEMO-STAGES "
STAGES = ("inspect", "import", "identify", "replay", "calibration", "report", "rrd")

#: Run in the child: wrap the two library calls, run the CLI, print their times on stderr.
_CHILD = f"""
MARK = {MARK!r}
import json, sys, time
import fieldkit.replay.calibrate as calibrate
import fieldkit.viz as viz
spent = {{"calibration": 0.0, "rrd": 0.0}}
def timed(name, fn):
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[name] += time.perf_counter() - start
    return wrapper
calibrate.twin_calibration = timed("calibration", calibrate.twin_calibration)
viz.write_rrd = timed("rrd", viz.write_rrd)
from fieldkit.cli import main
code = main(sys.argv[1:])
print(MARK + json.dumps(spent), file=sys.stderr)
sys.exit(code)
"""


def run_demo(out: Path, cache: Path, recordings: Path | None, workers: int | None = None) -> dict:
    """One ``fieldkit demo`` in a new process: wall seconds and the seconds of each stage."""
    env = {**os.environ, "FIELDKIT_CACHE_DIR": str(cache), "CI": "1"}
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # as in a normal install: byte code cached
    cmd = [sys.executable, "-c", _CHILD, "demo", "--out", str(out), "--json"]
    if workers is not None:
        cmd += ["--workers", str(workers)]
    if recordings is not None:
        cmd += ["--recordings", str(recordings)]
    start, cpu0 = time.perf_counter(), _children_cpu()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    wall, cpu = time.perf_counter() - start, _children_cpu() - cpu0
    if proc.returncode != 0:
        raise SystemExit(f"fieldkit demo failed (exit {proc.returncode}): {proc.stderr.strip()[-2000:]}")
    timings = json.loads(proc.stdout)["timings_s"]
    inner = next(json.loads(line[len(MARK):]) for line in proc.stderr.splitlines() if line.startswith(MARK))
    stages = {name: float(timings[name]) for name in STAGES if name in timings}
    if "calibration" not in timings:  # the demo times replay and report as a whole: take the inner calls out
        stages["calibration"] = inner["calibration"]
        stages["replay"] = stages.get("replay", 0.0) - inner["calibration"]
    if "rrd" not in timings:
        stages["rrd"] = inner["rrd"]
        stages["report"] = stages.get("report", 0.0) - inner["rrd"]
    return {"wall": wall, "cpu": cpu, "stages": stages}


def _children_cpu() -> float:
    """User + system CPU seconds of every finished child process (the demo and its worker processes)."""
    import resource

    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def precompiled(tmp: Path, recordings: Path | None) -> dict:
    """``fieldkit compile`` on an empty code cache, then one demo: wall seconds and libraries."""
    cache = tmp / "cache-precompiled"
    env = {**os.environ, "FIELDKIT_CACHE_DIR": str(cache), "CI": "1"}
    cmd = [sys.executable, "-m", "fieldkit", "compile"] + ([] if recordings is None else
                                                           ["--recordings", str(recordings)])
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    seconds = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"fieldkit compile failed (exit {proc.returncode}): {proc.stderr.strip()[-2000:]}")
    libraries = {p.name for p in cache.glob("*.so")}
    demo = run_demo(tmp / "demo-precompiled", cache, recordings)
    return {"compile": seconds, "libraries": len(libraries), "demo": demo["wall"],
            "new": len({p.name for p in cache.glob("*.so")} - libraries)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1, help="warm runs after the empty-cache one, each paired "
                        "with a --workers 1 run (default 1)")
    parser.add_argument("--recordings", type=Path, default=None, help="folder with paper_run/ and "
                        "excitation_run.mcap (default: the bundled recordings)")
    parser.add_argument("--precompile", action="store_true", help="also time `fieldkit compile` on an empty code "
                        "cache and one demo after it")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="fieldkit-bench-demo-") as tmp:
        cache = Path(tmp) / "cache"
        runs = [("empty code cache", run_demo(Path(tmp) / "demo", cache, args.recordings))]
        single = []
        for i in range(args.repeat):  # alternated, the order swapped every pair: a change of load moves both
            tag = f" #{i + 1}" if args.repeat > 1 else ""
            pair = [("warm" + tag, None), ("warm, 1 process" + tag, 1)]
            for label, workers in (pair if i % 2 == 0 else pair[::-1]):
                run = run_demo(Path(tmp) / "demo", cache, args.recordings, workers)
                (single if workers == 1 else runs).append((label, run))
        pre = precompiled(Path(tmp), args.recordings) if args.precompile else None
    head = (f"{'fieldkit demo':18s}" + "".join(f"{s:>12s}" for s in STAGES)
            + f"{'stages':>9s}{'command':>9s}{'CPU':>8s}")
    print("seconds per stage (replay without its calibration, report without its .rrd); command = wall time\n"
          "of the whole process (Python start-up and imports included); CPU = user + system seconds of the\n"
          f"command and its worker processes (1-minute load before: {os.getloadavg()[0]:.1f})")
    print(head)
    print("-" * len(head))
    for label, run in runs + single:
        st = run["stages"]
        print(f"{label:18s}" + "".join(f"{st.get(s, float('nan')):12.2f}" for s in STAGES)
              + f"{sum(st.values()):9.2f}{run['wall']:9.2f}{run['cpu']:8.2f}")
    cold = runs[0][1]["wall"]
    warms = [run["wall"] for _, run in runs[1:]]
    ones = [run["wall"] for _, run in single]
    warm, one = statistics.median(warms), statistics.median(ones)
    ratio = statistics.median(b / a for a, b in zip(warms, ones))
    print(f"\nwarm demo {warm:.2f} s median of {len(warms)} (range {min(warms):.2f}-{max(warms):.2f} s; target "
          f"<= 15 s), in one process (--workers 1) {one:.2f} s ({min(ones):.2f}-{max(ones):.2f} s): {ratio:.2f}x "
          f"by the median of the pairs; empty code cache {cold:.2f} s (compiling: {cold - min(warms):.2f} s)")
    if pre is not None:
        print(f"fieldkit compile on an empty code cache: {pre['compile']:.2f} s wall, {pre['libraries']} libraries; "
              f"the demo after it {pre['demo']:.2f} s, compiling {pre['new']} more; together {pre['compile'] + pre['demo']:.2f} s")
    emit("fieldkit demo, warm", f"{warm:.2f} s", f"--workers 1 {one:.2f} s", ratio, "<= 15 s")


if __name__ == "__main__":
    main()
