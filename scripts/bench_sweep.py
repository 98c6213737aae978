"""Benchmark of the paper sweep on every executor, all measured in this one run.

The full paper sweep (50 scales 0.7–2.5 × 1 seed × mpc, mpc-cbf × 100 s) is
run in this process (the baseline), on 2 local worker processes and on a
2-worker Dask LocalCluster, each into a fresh folder with the compiled code
already cached (the first, cold build is timed on its own). Prints wall time,
CPU time (this process and its workers), controller steps per second, the
speed-up over the in-process run, whether every executor returned the same
rows, and the machine's load average. Usage::

    python scripts/bench_sweep.py [--quick] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

from summary_table import emit

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout this script is in


def _cpu_s() -> float:
    """CPU seconds of this process and of its finished (joined) children: the work, whatever the load."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _loop_rows(tasks) -> None:
    """The sweep's groups in this process, controllers one by one (the loop before issue 20) and batched.

    Both call the sweep's own group function, interleaved twice (one by one, batched, one by one, batched)
    so a change of the machine's load moves both; prints steps/s, the ratio and the largest state
    difference between the two (the batch gives the same tables to rounding).
    """
    import numpy as np

    from fieldkit.study.sweep import _groups, _simulate_tasks

    steps = sum(round(t.duration_s / 0.1) for t in tasks)
    walls: dict[bool, list[float]] = {False: [], True: []}
    states: dict[bool, list] = {}
    for batch in (False, True, False, True):
        start = time.perf_counter()
        recs = [r for g in _groups(tasks) for r in _simulate_tasks(g, batch=batch)]
        walls[batch].append(time.perf_counter() - start)
        states[batch] = [r.states() for r in recs]
    diff = max(float(np.abs(a - b).max()) for a, b in zip(states[False], states[True]))
    one, many = min(walls[False]), min(walls[True])
    print(f"{'in-process loop':32s} {'wall s':>8s} {'steps/s':>9s}   (the sweep's groups, no files; best of 2)")
    print(f"{'  controllers one by one':32s} {one:8.1f} {steps / one:9.0f}   walls {walls[False][0]:.1f}, "
          f"{walls[False][1]:.1f} s")
    print(f"{'  controllers batched':32s} {many:8.1f} {steps / many:9.0f}   walls {walls[True][0]:.1f}, "
          f"{walls[True][1]:.1f} s; {one / many:.2f}x; largest state difference {diff:.1e} m")
    emit("sweep loop, batched controllers", f"{steps / many:.0f} steps/s", f"one by one {steps / one:.0f} steps/s",
         one / many, ">= 3x in-process steps/s")
    print(f"load {os.getloadavg()[0]:.1f}\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="8 scales x 20 s instead of 50 x 100 s")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--controllers", default="mpc,mpc-cbf")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        os.environ["FIELDKIT_CACHE_DIR"] = str(Path(tmp) / "cache")
        from fieldkit.study.executor import DaskExecutor, InProcessExecutor, ProcessPoolExecutor
        from fieldkit.study.sweep import SweepSpec, run_sweep, warm_code_cache

        spec = SweepSpec(scales="0.7:2.5:8" if args.quick else "0.7:2.5:50", seeds=1,
                         controllers=args.controllers, duration_s=20.0 if args.quick else 100.0)
        tasks = spec.tasks()
        steps = sum(round(t.duration_s / 0.1) for t in tasks)
        start = time.perf_counter()
        warm_code_cache(tasks)
        cold = time.perf_counter() - start
        print(f"paper sweep: {len(spec.scales)} scales x {len(spec.seeds)} seed x {', '.join(spec.controllers)} "
              f"x {spec.duration_s:g} s = {len(tasks)} runs, {steps} controller steps")
        print(f"compiling the controllers into an empty code cache: {cold:.1f} s (once; every run below loads it)\n")

        _loop_rows(tasks)
        n = args.workers
        runs = [("in-process (1 worker)", InProcessExecutor),
                (f"process pool, {n} workers", lambda: ProcessPoolExecutor(n)),
                (f"Dask LocalCluster, {n} workers", lambda: DaskExecutor("local", workers=n))]
        print(f"{'executor':32s} {'wall s':>8s} {'CPU s':>7s} {'steps/s':>9s} {'speed-up':>9s} {'same rows':>10s} "
              f"{'load':>5s}")
        base_wall = base_rows = None
        for i, (label, factory) in enumerate(runs):
            start, cpu = time.perf_counter(), _cpu_s()
            with factory() as executor:  # start-up (process spawn, cluster) counts: a user pays it too
                result = run_sweep(spec, Path(tmp) / f"sweep{i}", executor)
            wall, cpu = time.perf_counter() - start, _cpu_s() - cpu
            if base_wall is None:
                base_wall, base_rows = wall, result["rows"]
            same = "yes" if result["rows"] == base_rows else "NO"
            print(f"{label:32s} {wall:8.1f} {cpu:7.1f} {steps / wall:9.0f} {base_wall / wall:8.2f}x {same:>10s} "
                  f"{os.getloadavg()[0]:5.1f}", flush=True)
            if i == 0:
                emit("paper sweep in-process", f"{steps / wall:.0f} steps/s", f"{len(tasks)} runs, {wall:.1f} s",
                     None, ">= 3x today's steps/s")
            elif i == 1:
                emit(f"paper sweep, {label}", f"{wall:.1f} s", f"in-process {base_wall:.1f} s", base_wall / wall,
                     "<= 10 s (full sweep)")
        s = result["summary"]
        print(f"\nsummary: MPC-CBF vs MPC over {s['pairs']} pairs: MAE reduction {s['mean_mae_reduction_pct']:.1f} %, "
              f"effort increase {s['mean_effort_increase_pct']:.1f} %, CBF better in "
              f"{100 * s['fraction_cbf_better']:.0f} %")
        print(f"machine: {os.cpu_count()} CPUs; load = 1-min load average after each row (above the worker "
              "count, other processes share the cores and the wall times say more about them than about fieldkit)")


if __name__ == "__main__":
    main()
