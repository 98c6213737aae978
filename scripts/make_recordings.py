#!/usr/bin/env python3
"""Regenerate the sample recordings in recordings/ (reproducible: fixed seeds).

- recordings/paper_run/        rosbag2 (MCAP storage): the paper scenario, 100 s, disturbance scale 1
- recordings/excitation_run.mcap bare MCAP (ROS2 profile, zstd chunks): the identification excitation,
  600 s, calm-day disturbance scale 0.3

Both carry SLAM-like odometry noise (seeded) and the ground-truth disturbance.
Run: `make recordings` (or `python scripts/make_recordings.py [--out DIR]`).
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from fieldkit.control.excitation import ExcitationController
from fieldkit.control.registry import make_controller
from fieldkit.io.writers import write_recording
from fieldkit.metrics import tracking_metrics
from fieldkit.model.params import VesselParams
from fieldkit.sim import get_scenario, simulate

PAPER_SEED = 2024
EXCITATION_SEED = 7
EXCITATION_SCALE = 0.3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "recordings")
    parser.add_argument("--controller", default="mpc", help="controller of the paper run (default: mpc)")
    args = parser.parse_args()
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    params = VesselParams()

    paper = get_scenario("paper")
    ctrl = make_controller(args.controller, params)
    rec = simulate(ctrl, paper, seed=PAPER_SEED, params=params)
    target = out / "paper_run"
    if target.exists():
        shutil.rmtree(target)
    write_recording(rec, target, format="rosbag2-mcap", odom_noise=True, seed=PAPER_SEED)
    m = tracking_metrics(rec)
    print(f"{target}: {ctrl.name}, paper scenario scale 1, seed {PAPER_SEED}, MAE {m.mae_m:.3f} m, "
          f"effort {m.effort_n:.1f} N")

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
