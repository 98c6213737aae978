#!/usr/bin/env python3
"""Regenerate the sample recordings in recordings/ (reproducible: fixed seeds).

- recordings/paper_run/        rosbag2 (MCAP storage): the paper scenario under the NMPC (`mpc`), 100 s,
  disturbance scale 1, IMU at 10 Hz, RTK-grade odometry noise (1 cm white, 1 mm/sqrt(s) drift)
- recordings/paper_run_cbf/    the same water (same seed) under the NMPC + CBF tube filter (`mpc-cbf`)
- recordings/excitation_run.mcap bare MCAP (ROS2 profile, zstd chunks): the identification excitation,
  600 s, calm-day disturbance scale 0.3, SLAM-like odometry noise (the writer's default)

All carry seeded odometry noise, the ground-truth disturbance and `/controller/info` naming the controller.
Run: `make recordings` (or `python scripts/make_recordings.py [--out DIR]`).
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from fieldkit.control.excitation import ExcitationController
from fieldkit.io.writers import write_recording
from fieldkit.io.writers.noise import OdomNoise
from fieldkit.metrics import tracking_metrics
from fieldkit.model.params import VesselParams
from fieldkit.sim import get_scenario, scenario_controller, simulate

PAPER_SEED = 2024
EXCITATION_SEED = 7
EXCITATION_SCALE = 0.3
PAPER_IMU_HZ = 10.0
#: Odometry of an RTK-GNSS/INS-grade boat: the closure error of a replay then measures the replay, not a
#: localisation drift (with the writer's SLAM-like default, 5 mm/sqrt(s), the drift alone is ~5 cm at 100 s).
PAPER_ODOM_NOISE = OdomNoise(position_std_m=0.01, position_walk_m=0.001, heading_std_rad=0.005,
                             heading_walk_rad=0.001)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "recordings")
    parser.add_argument("--controller", default="mpc", help="controller of the paper run (default: mpc)")
    parser.add_argument("--skip-excitation", action="store_true", help="leave excitation_run.mcap as it is")
    args = parser.parse_args()
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    params = VesselParams()

    paper = get_scenario("paper")
    for controller, name in ((args.controller, "paper_run"), ("mpc-cbf", "paper_run_cbf")):
        ctrl = scenario_controller(controller, params, paper)
        rec = simulate(ctrl, paper, seed=PAPER_SEED, params=params, imu_rate_hz=PAPER_IMU_HZ)
        target = out / name
        if target.exists():
            shutil.rmtree(target)
        write_recording(rec, target, format="rosbag2-mcap", odom_noise=PAPER_ODOM_NOISE, seed=PAPER_SEED)
        m = tracking_metrics(rec)
        print(f"{target}: {ctrl.name}, paper scenario scale 1, seed {PAPER_SEED}, MAE {m.mae_m:.3f} m, "
              f"effort {m.effort_n:.1f} N")

    if not args.skip_excitation:
        exc = get_scenario("excitation", EXCITATION_SCALE)
        rec = simulate(ExcitationController(exc.duration_s, seed=EXCITATION_SEED, params=params), exc,
                       seed=EXCITATION_SEED, params=params)
        target = out / "excitation_run.mcap"
        target.unlink(missing_ok=True)
        write_recording(rec, target, format="mcap", odom_noise=True, seed=EXCITATION_SEED)
        print(f"{target}: excitation scenario scale {EXCITATION_SCALE}, seed {EXCITATION_SEED}, "
              f"{exc.duration_s:.0f} s")
    total = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    print(f"recordings/ total {total / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
