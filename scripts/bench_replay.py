"""Benchmark of the replay and of the lockstep closed loop, all in one process.

1. One closed-loop replay of the sample MPC recording (100 s) per controller:
   wall time (reconstruction + simulation + metrics), controller steps per
   second, closure error.
2. ``simulate_many`` (R runs in lockstep) against a loop of ``simulate``
   (the baseline, measured in the same run) on the paper scenario, with the
   largest state difference between the two (they must agree run for run).

Usage::

    python scripts/bench_replay.py [--runs 8] [--duration 100] [--controllers mpc mpc-cbf baseline]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--recording", type=Path, default=REPO / "recordings" / "paper_run")
    parser.add_argument("--controllers", nargs="+", default=["mpc", "mpc-cbf", "mpc-stiff", "baseline"])
    parser.add_argument("--runs", type=int, default=8, help="runs of the lockstep comparison")
    parser.add_argument("--duration", type=float, default=100.0, help="length of each lockstep run [s]")
    args = parser.parse_args()

    from fieldkit.io import open_recording
    from fieldkit.replay import replay_closed_loop
    from fieldkit.sim import get_scenario, scenario_controller, simulate, simulate_many

    rec = open_recording(args.recording)
    for name in args.controllers:  # build (and cache) every solver before timing
        scenario_controller(name, scenario=get_scenario("paper"))
    replay_closed_loop(rec, [args.controllers[0]], logged_controller=args.controllers[0])  # warm-up
    print(f"closed-loop replay of {args.recording.name} ({rec.duration_s:.0f} s), one run per controller "
          "(wall time includes the reconstruction and the metrics)")
    print("| controller | wall s | controller steps/s | MAE m | position MAE vs the log m |")
    print("|---|---|---|---|---|")
    for name in args.controllers:
        start = time.perf_counter()
        res = replay_closed_loop(rec, [name], logged_controller=name)
        wall = time.perf_counter() - start
        steps = res.metrics[name]["samples"]
        print(f"| {name} | {wall:.2f} | {steps / wall:.0f} | {res.metrics[name]['mae_m']:.4f} | "
              f"{res.closure_error_m:.4f} |")
    start = time.perf_counter()
    res = replay_closed_loop(rec, ["mpc", "mpc-cbf"])
    wall = time.perf_counter() - start
    print(f"| mpc + mpc-cbf, lockstep (mpc = the closure run) | {wall:.2f} | "
          f"{2 * res.metrics['mpc']['samples'] / wall:.0f} | – | {res.closure_error_m:.4f} |")

    sc = get_scenario("paper")
    print(f"\nlockstep: {args.runs} runs of {args.duration:.0f} s (paper scenario, half mpc, half mpc-cbf)")
    names = ["mpc" if j % 2 == 0 else "mpc-cbf" for j in range(args.runs)]
    seeds = list(range(args.runs))
    start = time.perf_counter()
    loop = [simulate(scenario_controller(n, scenario=sc), sc, seed=s, duration_s=args.duration)
            for n, s in zip(names, seeds)]
    t_loop = time.perf_counter() - start
    start = time.perf_counter()
    many = simulate_many([scenario_controller(n, scenario=sc) for n in names], sc, seeds, duration_s=args.duration)
    t_many = time.perf_counter() - start
    diff = max(float(np.abs(a.states() - b.states()).max()) for a, b in zip(loop, many))
    steps = args.runs * len(loop[0].states())
    print("| method | wall s | controller steps/s | speed-up |")
    print("|---|---|---|---|")
    print(f"| loop of simulate (baseline) | {t_loop:.2f} | {steps / t_loop:.0f} | 1.00 |")
    print(f"| simulate_many | {t_many:.2f} | {steps / t_many:.0f} | {t_loop / t_many:.2f} |")
    print(f"largest state difference between the two: {diff:.2e}")


if __name__ == "__main__":
    main()
