"""Benchmark of the paper sweep on every executor, all measured in this one run.

The full paper sweep (50 scales 0.7–2.5 × 1 seed × mpc, mpc-cbf × 100 s) is
run in this process (the baseline), on 2 local worker processes and on a
2-worker Dask LocalCluster, each into a fresh folder with the compiled code
already cached (the first, cold build is timed on its own). Prints wall time,
CPU time (this process and its workers), controller steps per second, the
speed-up over the in-process run, whether every executor returned the same
rows, and the machine's load average. Usage::

    python scripts/bench_sweep.py [--quick] [--workers 2] [--no-dask]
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
    """The sweep's groups in this process: the loop before issue 20 and the loop now, batched or not.

    All call the sweep's own group function, interleaved twice (each way once, then again) so a change of
    the machine's load moves all; prints the best wall and CPU time of each, steps/s on both, the ratios to
    the controllers one by one (the baseline: the same loop, one controller call per run and step) and to
    the loop before this branch (one by one, the water on numpy, plant step by step), and the largest
    state difference to the runs one by one (the same tables to rounding). Groups of half the sweep are
    what two workers would each batch if the sweep were cut into two work items (it is cut into
    ``fieldkit.study.sweep.TARGET_GROUPS``).
    """
    import numpy as np

    from fieldkit.study.sweep import _groups, _simulate_tasks

    steps = sum(round(t.duration_s / 0.1) for t in tasks)
    half = -(-len(tasks) // 2)
    before, base = "one by one, water on numpy (before)", "controllers one by one"
    ways = {before: (_groups(tasks), False, "numpy"), base: (_groups(tasks), False, "auto"),
            "controllers batched": (_groups(tasks), True, "auto"),
            f"batched, groups of {half}": ([tasks[:half], tasks[half:]], True, "auto")}
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in ways}
    states: dict[str, list] = {}
    for _ in range(2):
        for label, (groups, batch, code) in ways.items():
            start, cpu = time.perf_counter(), time.process_time()
            recs = [r for g in groups for r in _simulate_tasks(g, batch=batch, plant_code=code)]
            times[label].append((time.perf_counter() - start, time.process_time() - cpu))
            states[label] = [r.states() for r in recs]
    size = len(_groups(tasks)[0])
    print(f"{'in-process loop (no files)':36s} {'wall s':>7s} {'CPU s':>6s} {'steps/s':>8s} {'CPU steps/s':>11s} "
          f"{'vs one by one':>13s} {'vs before':>9s}   best of 2 (CPU ratios); the sweep's groups: {size} tasks")
    base_cpu, before_cpu = (min(v[1] for v in times[k]) for k in (base, before))
    for label, tv in times.items():
        wall, cpu = min(v[0] for v in tv), min(v[1] for v in tv)
        diff = max(float(np.abs(a - b).max()) for a, b in zip(states[label], states[base]))
        print(f"  {label:34s} {wall:7.1f} {cpu:6.1f} {steps / wall:8.0f} {steps / cpu:11.0f} {base_cpu / cpu:12.2f}x"
              f" {before_cpu / cpu:8.2f}x   walls {', '.join(f'{v[0]:.1f}' for v in tv)} s; largest state "
              f"difference {diff:.1e} m")
    best = min(times["controllers batched"], key=lambda v: v[1])[1]
    emit("sweep loop, batched controllers (CPU)", f"{steps / best:.0f} steps/s",
         f"one by one {steps / base_cpu:.0f} steps/s", base_cpu / best, ">= 3x in-process steps/s")
    emit("sweep loop, batched vs the loop before (CPU)", f"{steps / best:.0f} steps/s",
         f"before {steps / before_cpu:.0f} steps/s", before_cpu / best, ">= 3x in-process steps/s")
    print(f"load {os.getloadavg()[0]:.1f}\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="8 scales x 20 s instead of 50 x 100 s")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--controllers", default="mpc,mpc-cbf")
    parser.add_argument("--no-dask", action="store_true", help="skip the Dask LocalCluster row")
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
                (f"Dask LocalCluster, {n} workers", lambda: DaskExecutor("local", workers=n))][:2 if args.no_dask else 3]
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
                     None, ">= 3x issue 20's steps/s (ratio: bench_baseline)")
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
