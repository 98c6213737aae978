"""Twin experiment: is the replay's counterfactual true, and is its 95 % band honest?

Each trial is a simulated day on the river where the truth is known:

1. the boat (the paper's, or a heavier one) is identified from its own calm-day
   excitation run (600 s, scale 0.3, SLAM-like odometry), as a lab would;
2. controller A (mpc or mpc-cbf) runs on seeded water (waves, wind, current as
   a velocity) at a scale in 0.7-2.5; its log gets odometry noise (the bundled
   recordings' RTK level, or 3x it) and keeps or drops its 10 Hz IMU;
3. controller B runs on the *same* water: the true counterfactual;
4. fieldkit replays A's log with B (deployed settings, identified parameters,
   ``--calibrate K``) and the prediction is compared with the truth.

Per error source, the same replay is repeated with that source switched off
(true parameters; the true disturbance as a force table; the true disturbance
*process*, so the current acts as a velocity; the old replayed controller
configuration, w̄ fitted to τ̂ and a cross-track barrier, switched *on*; a
noise-free log), and the table says how much of the prediction error each
explains. Prints coverage, median band width and point errors over the grid.

    python scripts/bench_counterfactual.py [--trials 40] [--twins 8] [--duration 100] [--workers 2] [--seed-offset S]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from summary_table import emit

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout this script is in
os.environ.setdefault("CI", "1")

BOATS = {"paper": {}, "heavy": {"m11": 19.0, "m22": 36.0, "m33": 2.4, "d11": 7.5, "d22": 10.0, "d33": 1.8}}
SCALES = (0.7, 1.15, 1.6, 2.05, 2.5)


def identified(boat: str, folder: Path):
    """The parameter file of ``boat`` identified from its own calm-day excitation run (cached per process)."""
    from fieldkit.control.excitation import ExcitationController
    from fieldkit.io.writers.noise import OdomNoise, noisy_states
    from fieldkit.model.paramfile import load_parameter_file
    from fieldkit.model.params import VesselParams
    from fieldkit.sim import get_scenario, simulate
    from fieldkit.sysid import identify

    path = folder / f"{boat}.toml"
    if not path.exists():
        true = VesselParams(**BOATS[boat])
        exc = get_scenario("excitation", 0.3)
        rec = simulate(ExcitationController(exc.duration_s, seed=7, params=true), exc, seed=7, params=true)
        tables = dict(rec.tables)
        tables["state"] = noisy_states(rec.table("state"), OdomNoise(), 7)
        from fieldkit.recording.recording import Recording

        identify(Recording(tables, rec.meta)).save(path)
    return load_parameter_file(path)


def trial(spec: dict) -> dict:
    from fieldkit.io.writers.noise import OdomNoise, noisy_states
    from fieldkit.metrics import tracking_metrics
    from fieldkit.model.paramfile import ParameterFile
    from fieldkit.model.params import VesselParams
    from fieldkit.recording.recording import Recording
    from fieldkit.replay.counterfactual import TrueWater, build_controller, replay_closed_loop
    from fieldkit.replay.deployed import deployed_controllers
    from fieldkit.sim import get_scenario, simulate_many

    folder = Path(spec["folder"])
    pfile = identified(spec["boat"], folder)
    true = VesselParams(**BOATS[spec["boat"]])
    scen = replace(get_scenario("paper", spec["scale"]), duration_s=spec["duration"])
    a, b = spec["logged"], spec["other"]
    blank = Recording({}, {})
    dep = deployed_controllers((a, b), blank, None, None)
    ctrls = [build_controller(dep[a], pfile.params), build_controller(dep[b], pfile.params)]
    runs = simulate_many(ctrls, scen, [spec["seed"]] * 2, params=true, imu_rate_hz=10.0)
    truth = {a: runs[0], b: runs[1]}
    m_a, m_b = (tracking_metrics(truth[c]) for c in (a, b))
    true_change = 100 * (m_b.mae_m - m_a.mae_m) / m_a.mae_m
    level = spec["noise"]
    noise = OdomNoise(position_std_m=0.01 * level, position_walk_m=0.001 * level, heading_std_rad=0.005 * level,
                      heading_walk_rad=0.001 * level)

    def log_of(rec: Recording, noisy: bool = True, imu: bool = spec["imu"]) -> Recording:
        tables = {k: v for k, v in rec.tables.items() if k in ("state", "thrust", "reference", "imu", "disturbance")}
        if not imu:
            tables.pop("imu", None)
        if noisy:
            tables["state"] = noisy_states(rec.table("state"), noise, spec["seed"] + 1000)
        return Recording(tables, {"controller": a, "source": "twin-trial"})

    log = log_of(truth[a])
    t0 = time.perf_counter()
    full = replay_closed_loop(log, (b,), parameters=pfile, calibrate=spec["twins"], seed=spec["seed"])
    seconds = time.perf_counter() - t0
    d = full.differences[b]
    lo, hi = d["band95"]["mae_pct"]
    pred_mae = full.metrics[b]["mae_m"]
    out = {**{k: spec[k] for k in ("boat", "scale", "seed", "logged", "imu", "noise")},
           "true_change": true_change, "pred_change": d["mae_pct"], "cal_change": d["median"]["mae_pct"],
           "lo": lo, "hi": hi, "covered": bool(lo <= true_change <= hi), "width": hi - lo,
           "mae_err_pct": 100 * abs(pred_mae - m_b.mae_m) / m_b.mae_m, "verdict": d["verdict"],
           "closure_m": full.info["trust"]["closure_error_m"], "floor_m": full.info["trust"]["noise_floor_m"],
           "seconds": seconds}
    # error sources: each switched off (or, for the old settings, on) in turn; point predictions, no band
    variants = {
        "true parameters": dict(parameters=ParameterFile(true)),
        "true disturbance (force)": dict(disturbance=full.disturbance[["X_true", "Y_true", "N_true"]].rename(
            columns={"X_true": "X", "Y_true": "Y", "N_true": "N"})),
        "true process (current as velocity), true params": dict(parameters=ParameterFile(true),
                                                                 disturbance=TrueWater(scen, spec["seed"])),
        "noise-free log": dict(rec=log_of(truth[a], noisy=False)),
        "old settings ON (w_bar observed, cross-track)": dict(w_bar="observed", config=spec["cross_track"]),
    }
    for label, kw in variants.items():
        rec = kw.pop("rec", log)
        kw.setdefault("parameters", pfile)
        r = replay_closed_loop(rec, (b,), **kw)
        out[label] = r.differences[b]["mae_pct"] - true_change
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--twins", type=int, default=8)
    parser.add_argument("--duration", type=float, default=100.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed-offset", type=int, default=0,
                        help="Added to every trial's seed: a held-out grid of other water and other noise")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="bench-cf-"))
    cross = folder / "cross-track.toml"
    cross.write_text('[cbf]\nbarrier = "cross-track"\n')
    specs = []
    i = 0
    for boat in BOATS:
        for logged in ("mpc", "mpc-cbf"):
            for scale in SCALES:
                for seed in (11, 12):
                    specs.append({"folder": str(folder), "boat": boat, "logged": logged,
                                  "other": "mpc-cbf" if logged == "mpc" else "mpc", "scale": scale,
                                  "seed": seed + 100 * i + args.seed_offset, "imu": i % 2 == 0, "noise": 1.0 if i % 4 < 2 else 3.0,
                                  "twins": args.twins, "duration": args.duration, "cross_track": str(cross)})
                    i += 1
    specs = specs[:args.trials]
    for boat in BOATS:  # identify each boat once, before the pool forks
        identified(boat, folder)
    start = time.perf_counter()
    rows = []

    def done(row: dict) -> None:  # one line per finished trial, so a long run shows where it is
        rows.append(row)
        print(f"[{len(rows)}/{len(specs)}] {row['boat']} {row['logged']} scale {row['scale']} imu {row['imu']} "
              f"noise {row['noise']}x: true {row['true_change']:+.2f} %, predicted {row['pred_change']:+.2f} %, "
              f"band {row['lo']:+.2f} .. {row['hi']:+.2f} ({'in' if row['covered'] else 'OUT'}), "
              f"{row['seconds']:.0f} s", flush=True)

    if args.workers > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(args.workers) as pool:
            for row in pool.map(trial, specs):
                done(row)
    else:
        for spec in specs:
            done(trial(spec))
    wall = time.perf_counter() - start
    import pandas as pd

    df = pd.DataFrame(rows)
    pd.set_option("display.width", 200)
    print(df[["boat", "scale", "logged", "imu", "noise", "true_change", "pred_change", "cal_change", "lo", "hi",
              "covered", "verdict", "closure_m", "floor_m", "seconds"]].round(3).to_string(index=False))
    err = (df["cal_change"] - df["true_change"]).abs()
    raw = (df["pred_change"] - df["true_change"]).abs()
    print(f"\n{len(df)} trials, {args.twins} twins each, {args.duration:g} s runs, {wall:.0f} s wall "
          f"({args.workers} workers)")
    print(f"coverage of the 95 % band: {int(df['covered'].sum())}/{len(df)} = {100 * df['covered'].mean():.1f} %")
    print(f"median band width: {df['width'].median():.2f} points (max {df['width'].max():.2f})")
    print(f"median error of the predicted MAE change: {err.median():.2f} points calibrated, {raw.median():.2f} "
          f"uncalibrated (max {err.max():.2f})")
    print(f"median error of the predicted counterfactual MAE: {df['mae_err_pct'].median():.2f} % "
          f"(max {df['mae_err_pct'].max():.2f} %)")
    print(f"closure error: median {100 * df['closure_m'].median():.2f} cm, noise floor "
          f"{100 * df['floor_m'].median():.2f} cm; above the floor: median "
          f"{100 * (df['closure_m'] - df['floor_m']).median():.2f} cm, max {100 * (df['closure_m'] - df['floor_m']).max():.2f} cm")
    print(f"median replay + calibration time per trial: {df['seconds'].median():.1f} s")
    emit("counterfactual, 95 % band coverage", f"{100 * df['covered'].mean():.1f} %",
         f"{len(df)} twin trials", None, "95 % nominal")
    print("\nerror source                                         median |error| [points]   error removed vs full")
    full = raw.median()
    print(f"  {'full pipeline (uncalibrated point)':<52} {full:8.2f}")
    for label in ("true parameters", "true disturbance (force)", "true process (current as velocity), true params",
                  "noise-free log", "old settings ON (w_bar observed, cross-track)"):
        v = df[label].abs().median()
        share = (full - v) / full if full > 0 else math.nan
        print(f"  {label:<52} {v:8.2f}   {100 * share:+6.0f} %")
    print(f"\nverdicts: {df['verdict'].value_counts().to_dict()}")
    sys.exit(0)


if __name__ == "__main__":
    main()
