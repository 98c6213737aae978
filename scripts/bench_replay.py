"""Benchmark of the replay and of the lockstep closed loop, all in one process.

0. Reconstruction accuracy: the disturbance reconstructed from the odometry
   alone (Savitzky–Golay, the baseline) and fused with the IMU, against the
   simulator's truth, on the sample recordings and on simulated runs (clean,
   with the sample odometry noise and a 50 Hz IMU, with a noisy and biased
   IMU); and the closure error of the MPC replay with each.
1. One closed-loop replay of the sample MPC recording (100 s) per controller:
   wall time (reconstruction + simulation + metrics), controller steps per
   second, closure error.
2. ``simulate_many`` (R runs in lockstep) against a loop of ``simulate``
   (the baseline, measured in the same run) on the paper scenario, with the
   largest state difference between the two (they must agree run for run).

Usage::

    python scripts/bench_replay.py [--runs 8] [--duration 100] [--controllers mpc mpc-cbf baseline]
    python scripts/bench_replay.py --reconstruction-only
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from summary_table import emit

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout this script is in

REPO = Path(__file__).resolve().parents[1]


def _without_imu(rec: Any) -> Any:
    from fieldkit.recording.recording import Recording

    return Recording({r: df for r, df in rec.tables.items() if r != "imu"}, rec.meta)


def reconstruction_table(recording: Path) -> None:
    """Section 0: reconstruction error against the truth, odometry only vs fused with the IMU."""
    from fieldkit.io import open_recording
    from fieldkit.io.writers.noise import OdomNoise, add_odometry_noise
    from fieldkit.metrics import position_mae
    from fieldkit.model.params import VesselParams
    from fieldkit.replay import reconstruct_disturbance, replay_closed_loop
    from fieldkit.replay.reconstruct import disturbance_rms_error
    from fieldkit.sim import get_scenario, scenario_controller, simulate

    paper = get_scenario("paper")
    rtk = OdomNoise(position_std_m=0.01, position_walk_m=0.001, heading_std_rad=0.005, heading_walk_rad=0.001)
    clean10 = simulate(scenario_controller("mpc", VesselParams(), paper), paper, seed=2024, imu_rate_hz=10.0)
    clean50 = simulate(scenario_controller("mpc", VesselParams(), paper), paper, seed=2024, imu_rate_hz=50.0)
    noisy50 = add_odometry_noise(clean50, seed=2024, noise=rtk)
    imu = noisy50.table("imu").copy()
    rng = np.random.default_rng(7)
    imu["ax"] += 0.02 * rng.standard_normal(len(imu)) + 0.10
    imu["ay"] += 0.02 * rng.standard_normal(len(imu)) - 0.10
    imu["wz"] += 0.002 * rng.standard_normal(len(imu)) + 0.005
    cases = [(recording.name, open_recording(recording)),
             ("paper_run_cbf", open_recording(REPO / "recordings" / "paper_run_cbf")),
             ("simulator, exact states, IMU 10 Hz", clean10),
             ("simulator, sample odometry noise, IMU 50 Hz", noisy50),
             ("same, IMU 0.02 m/s² + 0.002 rad/s noise, 0.1 m/s² bias", noisy50.with_tables(imu=imu))]
    print("reconstructed disturbance vs the simulator's truth (RMS error; force = horizontal force vector)")
    print("| run | method | force % | X N | Y N | N N m | ms | notes |")
    print("|---|---|---|---|---|---|---|---|")
    for label, rec in cases:
        for use_imu in (False, True):
            start = time.perf_counter()
            tau = reconstruct_disturbance(rec, use_imu=use_imu)
            ms = 1e3 * (time.perf_counter() - start)
            e = disturbance_rms_error(tau)
            if e is None:
                continue
            a = tau.attrs
            extra = (f"window {a['window_s']} s" if a["method"] == "odometry" else
                     f"windows {a['window_s'][0]}/{a['window_s'][1]} s, crossover {a['crossover_hz']:.3f} Hz, bias ax {a['imu_bias']['ax']:+.3f} "
                     f"ay {a['imu_bias']['ay']:+.3f} m/s², wz {a['imu_bias']['wz']:+.4f} rad/s")
            print(f"| {label} | {a['method']} | {100 * e['force_rel']:.1f} | {e['X_n']:.3f} | {e['Y_n']:.3f} | "
                  f"{e['N_nm']:.3f} | {ms:.0f} | {extra} |")
    # the sample recordings are these simulations (scripts/make_recordings.py) with odometry noise added
    exact = {recording.name: clean10, "paper_run_cbf": simulate(scenario_controller("mpc-cbf", VesselParams(), paper),
                                                                 paper, seed=2024, imu_rate_hz=10.0)}
    print("\nclosure of the replay of the logged controller (position MAE against the log, and against the "
          "exact trajectory the log's odometry noise hides)")
    print("| recording | method | closure vs log m | closure vs exact m | log vs exact m |")
    print("|---|---|---|---|---|")
    for label, rec in cases[:2]:
        x = exact[label].states()
        logged = rec.states()
        n = min(len(x), len(logged))
        floor = position_mae(logged[:n, 0] - x[:n, 0], logged[:n, 1] - x[:n, 1])
        for method, r in (("odometry", _without_imu(rec)), ("imu+odometry", rec)):
            res = replay_closed_loop(r, ["mpc"])  # the closure run: the controller named in the log
            c = res.runs["closure"].states()
            m = min(len(c), len(x))
            print(f"| {label} | {method} | {res.closure_error_m:.4f} | "
                  f"{position_mae(c[:m, 0] - x[:m, 0], c[:m, 1] - x[:m, 1]):.4f} | {floor:.4f} |")
    print()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--recording", type=Path, default=REPO / "recordings" / "paper_run")
    parser.add_argument("--controllers", nargs="+", default=["mpc", "mpc-cbf", "mpc-stiff", "baseline"])
    parser.add_argument("--runs", type=int, default=8, help="runs of the lockstep comparison")
    parser.add_argument("--duration", type=float, default=100.0, help="length of each lockstep run [s]")
    parser.add_argument("--reconstruction-only", action="store_true", help="only section 0")
    args = parser.parse_args()

    reconstruction_table(args.recording)
    if args.reconstruction_only:
        return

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
    emit(f"simulate_many, {args.runs} runs lockstep", f"{steps / t_many:.0f} steps/s",
         f"loop of simulate {steps / t_loop:.0f} steps/s", t_loop / t_many, "-")


if __name__ == "__main__":
    main()
