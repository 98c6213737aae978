"""The paper sweep in-process: this checkout against the code of an earlier commit, in the same run.

Issue 20's target "in-process controller steps per second >= 3x today's figure
measured by the same script" names a figure of the code as it was when the
issue was filed (``91d465b``, the last commit before it: the in-process sweep
took 38.7-40.8 s then). This script measures that code and this checkout on
this machine now, so the ratio does not compare two machines' loads:

- the earlier commit's ``fieldkit/`` is extracted with ``git archive`` into a
  temporary folder (nothing in the repository changes);
- each side runs in its own Python process, with its own empty code cache that
  is filled once before the timing (compiling is not a controller step);
- the two sides alternate, ``--pairs`` times, the order swapped on every pair,
  so a change of the machine's load moves both;
- each timed run is the whole in-process ``run_sweep`` of the paper sweep
  (50 scales 0.7-2.5 x 1 seed x mpc, mpc-cbf x 100 s = 100 000 controller
  steps), rows and files included, exactly what the issue's figure timed.

Prints each run's wall and CPU time, the medians, steps/s and their ratio, the
median of the pairs' ratios (the headline: each pair ran back to back, so a
neighbour's load, which on a shared virtual machine can take half the cores
for minutes, moves both of its sides), and
the summary of both sides' sweeps (their MAE and effort figures agree to the
numerics of the two versions). Usage::

    python scripts/bench_baseline.py [--rev 91d465b] [--pairs 3] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from summary_table import emit

HERE = Path(__file__).resolve().parents[1]

# Run in a child process with the checkout to measure first on sys.path; prints one JSON line.
CHILD = r"""
import json, os, sys, time
sys.path.insert(0, sys.argv[1])
import fieldkit
assert fieldkit.__file__.startswith(sys.argv[1]), fieldkit.__file__
try:
    from fieldkit.study.executor import InProcessExecutor
    from fieldkit.study.sweep import SweepSpec, run_sweep, warm_code_cache
except ImportError:  # the layout before the study package
    from fieldkit.replay.executor import InProcessExecutor
    from fieldkit.replay.sweep import SweepSpec, run_sweep, warm_code_cache
quick, out, warm = sys.argv[2] == "1", sys.argv[3], sys.argv[4] == "1"
spec = SweepSpec(scales="0.7:2.5:8" if quick else "0.7:2.5:50", seeds=1, controllers="mpc,mpc-cbf",
                 duration_s=20.0 if quick else 100.0)
tasks = spec.tasks()
if warm:
    warm_code_cache(tasks)
    print(json.dumps({"warm": True}))
    raise SystemExit(0)
steps = sum(round(t.duration_s / 0.1) for t in tasks)
start, cpu = time.perf_counter(), time.process_time()
with InProcessExecutor() as executor:
    result = run_sweep(spec, out, executor)
wall, cpu = time.perf_counter() - start, time.process_time() - cpu
s = result["summary"]
print(json.dumps({"wall": wall, "cpu": cpu, "steps": steps, "runs": len(tasks),
                  "mae": s["mean_mae_reduction_pct"], "effort": s["mean_effort_increase_pct"]}))
"""


def _cpu_ticks() -> tuple[int, int]:
    """(steal, total) jiffies of all CPUs from /proc/stat: the host's share taken from this virtual machine."""
    try:
        fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:9]]
    except (OSError, ValueError):
        return 0, 0
    return fields[7], sum(fields)


def _side(checkout: Path, cache: Path, quick: bool, out: Path, warm: bool = False) -> dict:
    env = {**os.environ, "FIELDKIT_CACHE_DIR": str(cache), "PYTHONDONTWRITEBYTECODE": "1"}
    done = subprocess.run([sys.executable, "-c", CHILD, str(checkout), "1" if quick else "0", str(out),
                           "1" if warm else "0"], env=env, capture_output=True, text=True, cwd=checkout)
    if done.returncode != 0:
        raise SystemExit(f"the run of {checkout} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rev", default="91d465b", help="the earlier commit (default: issue 20's baseline)")
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="8 scales x 20 s instead of 50 x 100 s")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "base"
        base.mkdir()
        archive = subprocess.run(["git", "-C", str(HERE), "archive", args.rev, "fieldkit"],
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(base)], input=archive, check=True)
        sides = {f"{args.rev} (issue 20's baseline)": base, "this checkout": HERE}
        for i, checkout in enumerate(sides.values()):
            _side(checkout, Path(tmp) / f"cache{i}", args.quick, Path(tmp) / f"warm{i}", warm=True)
        print(f"in-process paper sweep, {args.pairs} pairs, order swapped each pair; code caches filled first")
        print(f"{'side':34s} {'wall s':>7s} {'CPU s':>6s} {'steps/s':>8s}  MAE / effort change  load  steal (the "
              "host's share of the CPUs during the run, /proc/stat)")
        results: dict[str, list[dict]] = {k: [] for k in sides}
        for p in range(args.pairs):
            order = list(sides.items()) if p % 2 == 0 else list(reversed(sides.items()))
            for label, checkout in order:
                i = list(sides).index(label)
                steal, total = _cpu_ticks()
                r = _side(checkout, Path(tmp) / f"cache{i}", args.quick, Path(tmp) / f"run{i}-{p}")
                steal, total = (a - b for a, b in zip(_cpu_ticks(), (steal, total)))
                results[label].append(r)
                print(f"{label:34s} {r['wall']:7.1f} {r['cpu']:6.1f} {r['steps'] / r['wall']:8.0f}  "
                      f"{r['mae']:+.1f} % / {r['effort']:+.1f} %   {os.getloadavg()[0]:.1f}  "
                      f"{100 * steal / max(total, 1):.0f} %", flush=True)
        (old_label, old), (new_label, new) = results.items()
        med = {k: (statistics.median(r["wall"] for r in v), statistics.median(r["cpu"] for r in v))
               for k, v in results.items()}
        steps = new[0]["steps"]
        (ow, oc), (nw, nc) = med[old_label], med[new_label]
        print(f"\nmedians: {old_label} {ow:.1f} s wall / {oc:.1f} s CPU = {steps / ow:.0f} steps/s; "
              f"this checkout {nw:.1f} s / {nc:.1f} s = {steps / nw:.0f} steps/s")
        pair_wall = statistics.median(o["wall"] / n["wall"] for o, n in zip(old, new))
        pair_cpu = statistics.median(o["cpu"] / n["cpu"] for o, n in zip(old, new))
        print(f"ratio of the medians: {ow / nw:.2f}x by wall time, {oc / nc:.2f}x by CPU time; median of the "
              f"{len(new)} pairs' ratios (each pair run back to back): {pair_wall:.2f}x by wall, {pair_cpu:.2f}x by "
              f"CPU ({new[0]['runs']} runs, {steps} controller steps)")
        emit("paper sweep in-process vs issue 20's code", f"{steps / nw:.0f} steps/s",
             f"{args.rev} {steps / ow:.0f} steps/s", pair_wall, ">= 3x in-process steps/s")


if __name__ == "__main__":
    main()
