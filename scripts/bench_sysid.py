"""Monte Carlo benchmark of ``fieldkit.sysid.identify`` against a naive output-error fit.

Simulates ``--runs`` seeded 10-minute excitation recordings (the ``excitation``
scenario: the paper's wind, waves and current at ``--scale``, default 0.3)
with SLAM-like odometry noise (:class:`fieldkit.sysid.OdomNoise`), identifies
each one, and prints per parameter the bias and RMS of the relative error and
the fraction of runs whose 95 % interval contains the truth, plus the fit
time; then the same for the naive baseline measured in the same process: a
plain ``least_squares`` output-error fit (TRF, finite-difference Jacobian,
initial states fixed to the measured ones, no bias, textbook s²(JᵀJ)⁻¹
intervals) on the same segments from the same equation-error start.

Columns: ``cover95`` against the simulator's hydrodynamic truth; ``eff cover``
against the effective damping (truth + the heading-averaged air drag of the
wind, which a model without wind cannot tell apart from d11, d22); ``NW0``
with the segment-clustered sandwich without Newey–West lag; ``iid`` with the
textbook s²(JᵀJ)⁻¹; ``z RMS`` = RMS of (estimate − truth) / std (≈ 1.05 when
calibrated). ``--no-wind`` removes the wind (diagnosis).

With ``--perturb P`` each run's true m/d parameters are drawn uniformly
within ±P of the paper's (default 0.1), so a fit cannot profit from starting
near the paper's values.

    python scripts/bench_sysid.py            # 200 runs (a few minutes)
    python scripts/bench_sysid.py --runs 20  # quick look
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
from summary_table import emit

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fieldkit.io.writers.noise import add_odometry_noise  # noqa: E402
from fieldkit.model.params import HYDRO_NAMES, VesselParams  # noqa: E402
from fieldkit.sim.batch import simulate_excitation_batch  # noqa: E402
from fieldkit.sim.scenarios import get_scenario  # noqa: E402
from fieldkit.sysid import identify  # noqa: E402
from fieldkit.sysid.equation_error import equation_error  # noqa: E402
from fieldkit.sysid.prepare import prepare  # noqa: E402
from fieldkit.sysid.segment_sim import SegmentBatch, SegmentSimulator  # noqa: E402


def air_drag_damping(scenario) -> np.ndarray:
    """Linear damping the wind adds (heading-averaged −∂X/∂u, −∂Y/∂v at rest) for the six parameters.

    The plant's wind force depends on the boat's velocity through the relative wind, so a fit without a wind
    model identifies d11, d22 *plus* this air drag: the effective damping of the boat in that wind.
    """
    from fieldkit.sim.disturbances import wind_force

    out = np.zeros(6)
    if scenario.wind is None or scenario.scale == 0:
        return out
    e, s = 1e-5, scenario.scale
    psis = np.linspace(-np.pi, np.pi, 361)[:-1]
    out[3] = -np.mean([wind_force(scenario.wind, p, e, 0)[0] - wind_force(scenario.wind, p, -e, 0)[0]
                       for p in psis]) / (2 * e) * s
    out[4] = -np.mean([wind_force(scenario.wind, p, 0, e)[1] - wind_force(scenario.wind, p, 0, -e)[1]
                       for p in psis]) / (2 * e) * s
    return out


def naive_fit(rec, segment_s: float = 20.0, holdout: float = 0.2):
    """Plain output-error least squares: FD Jacobian, measured initial states, no bias, iid covariance."""
    from scipy.optimize import least_squares
    from scipy.stats import t as student_t

    t0 = time.perf_counter()
    base = VesselParams()
    prep = prepare(rec, segment_s=segment_s, holdout=holdout)
    seg = prep.fit
    theta0 = np.maximum(equation_error(seg, base.a_d, base.b_d).theta, 1e-3)
    sim = SegmentSimulator((), sensitivities=False)
    z0 = np.column_stack([np.nan_to_num(seg.pose[:, 0, 2]), seg.y[:, 0]])
    zero_env = np.zeros((seg.count, 5))
    p_full = np.concatenate([theta0, [base.a_d, base.b_d], np.ones(4)])
    mask, batch = seg.mask, SegmentBatch(seg.F, seg.H)

    def fun(theta):
        p = p_full.copy()
        p[:6] = theta
        Z = sim.run(z0, zero_env, batch, p)[..., 1:]
        r = (Z - seg.y)[mask].ravel()
        return r if np.all(np.isfinite(r)) else np.full(r.shape, 1e6)

    sol = least_squares(fun, theta0, jac="2-point", bounds=(np.full(6, 1e-6), np.full(6, np.inf)), method="trf")
    n, p = sol.fun.size, 6
    s2 = 2 * sol.cost / (n - p)
    cov = s2 * np.linalg.pinv(sol.jac.T @ sol.jac)
    std = np.sqrt(np.diag(cov))
    q = student_t.ppf(0.975, n - p)
    return sol.x, sol.x - q * std, sol.x + q * std, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--scale", type=float, default=0.3)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--perturb", type=float, default=0.1)
    ap.add_argument("--seed", type=int, default=1000, help="first seed")
    ap.add_argument("--batch", type=int, default=50, help="runs simulated together")
    ap.add_argument("--no-naive", action="store_true")
    ap.add_argument("--no-wind", action="store_true", help="diagnosis: scenario without wind (no air drag)")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args(argv)

    rng = np.random.default_rng(args.seed)
    paper = VesselParams()
    truths = []
    for _ in range(args.runs):
        factors = rng.uniform(1 - args.perturb, 1 + args.perturb, 6)
        truths.append(VesselParams.from_vector(paper.to_vector()[:6] * factors, names=HYDRO_NAMES))
    seeds = [args.seed + i for i in range(args.runs)]
    scenario = get_scenario("excitation", args.scale)
    if args.no_wind:
        scenario = dataclasses.replace(scenario, wind=None)
    print(f"bench_sysid: {args.runs} excitation runs of {args.duration:g} s at 10 Hz, disturbance scale "
          f"{args.scale:g}, odometry noise on, true m/d within ±{100 * args.perturb:g} % of the paper's")
    identify(simulate_excitation_batch([0], scale=args.scale, duration_s=60.0)[0])  # compile/load once
    drag = air_drag_damping(scenario)
    ours = {"err": [], "cover": [], "cover_iid": [], "cover_lag0": [], "cover_eff": [], "rel_std": [], "z": [],
            "time": [], "warn": 0}
    naive = {"err": [], "cover": [], "time": []}
    sim_time = 0.0
    for b0 in range(0, args.runs, args.batch):
        idx = list(range(b0, min(b0 + args.batch, args.runs)))
        t = time.perf_counter()
        recs = simulate_excitation_batch([seeds[i] for i in idx], scale=args.scale, duration_s=args.duration,
                                         params=[truths[i] for i in idx], scenario=scenario)
        sim_time += time.perf_counter() - t
        for i, rec in zip(idx, recs):
            rec = add_odometry_noise(rec, seed=seeds[i] + 7_000_000)
            true = truths[i].to_vector()[:6]
            t = time.perf_counter()
            res = identify(rec)
            ours["time"].append(time.perf_counter() - t)
            df = res.to_pandas().loc[list(HYDRO_NAMES)]
            val = df["value"].to_numpy()
            ours["err"].append(val / true - 1)
            ours["cover"].append((df["ci95_lo"].to_numpy() <= true) & (true <= df["ci95_hi"].to_numpy()))
            ours["cover_eff"].append((df["ci95_lo"].to_numpy() <= true + drag) & (true + drag <= df["ci95_hi"].to_numpy()))
            half0 = np.array(res.info["std_nw_lag0"][:6]) * np.array(res.info["t95_nw_lag0"][:6])
            ours["cover_lag0"].append(np.abs(val - true) <= half0)
            half_iid = (df["ci95_hi"] - df["ci95_lo"]).to_numpy() / 2 * df["std_iid"].to_numpy() / df["std"].to_numpy()
            ours["cover_iid"].append(np.abs(val - true) <= half_iid)
            ours["rel_std"].append(df["rel_std"].to_numpy())
            ours["z"].append((val - true) / df["std"].to_numpy())
            ours["warn"] += bool(res.warnings)
            if not args.no_naive:
                x, lo, hi, dt = naive_fit(rec)
                naive["err"].append(x / true - 1)
                naive["cover"].append((lo <= true) & (true <= hi))
                naive["time"].append(dt)
        print(f"  {idx[-1] + 1}/{args.runs} runs done", file=sys.stderr, flush=True)

    def table(name, d, extra=True):
        err = np.array(d["err"]) * 100
        cover = np.array(d["cover"]).mean(axis=0) * 100
        print(f"\n{name}")
        head = f"{'param':>6} {'bias %':>8} {'RMS %':>8} {'cover95 %':>10}"
        if extra:
            head += f" {'eff cover %':>12} {'NW0 cover %':>12} {'iid cover %':>12} {'mean std %':>11} {'z RMS':>6}"
        print(head)
        rows = {}
        for j, n in enumerate(HYDRO_NAMES):
            line = f"{n:>6} {err[:, j].mean():8.3f} {np.sqrt(np.mean(err[:, j] ** 2)):8.3f} {cover[j]:10.1f}"
            rows[n] = {"bias_pct": float(err[:, j].mean()), "rms_pct": float(np.sqrt(np.mean(err[:, j] ** 2))),
                       "coverage_pct": float(cover[j])}
            if extra:
                ci = np.array(d["cover_iid"]).mean(axis=0)[j] * 100
                rs = np.array(d["rel_std"]).mean(axis=0)[j] * 100
                zr = float(np.sqrt(np.mean(np.array(d["z"])[:, j] ** 2)))
                ce = np.array(d["cover_eff"]).mean(axis=0)[j] * 100
                c0 = np.array(d["cover_lag0"]).mean(axis=0)[j] * 100
                line += f" {ce:12.1f} {c0:12.1f} {ci:12.1f} {rs:11.3f} {zr:6.2f}"
                rows[n].update(effective_truth_coverage_pct=float(ce), nw_lag0_coverage_pct=float(c0),
                               iid_coverage_pct=float(ci), mean_rel_std_pct=float(rs), z_rms=zr)
            print(line)
        tm = np.array(d["time"])
        pooled = float(np.array(d["cover"]).mean() * 100)
        print(f"pooled coverage {pooled:.1f} %; fit time median {np.median(tm):.3f} s, "
              f"p95 {np.percentile(tm, 95):.3f} s, max {tm.max():.3f} s")
        return {"params": rows, "pooled_coverage_pct": pooled, "fit_time_median_s": float(np.median(tm)),
                "fit_time_p95_s": float(np.percentile(tm, 95)), "fit_time_max_s": float(tm.max())}

    out = {"runs": args.runs, "scale": args.scale, "duration_s": args.duration, "perturb": args.perturb,
           "wind": not args.no_wind,
           "simulation_time_s": sim_time}
    print(f"\nsimulated {args.runs} runs in {sim_time:.1f} s (batched)")
    print("air drag of the wind (added to d11, d22 in 'eff cover'): "
          f"{drag[3]:.4f} ({100 * drag[3] / paper.d11:.2f} % of d11), {drag[4]:.4f} kg/s ({100 * drag[4] / paper.d22:.2f} % of d22)")
    out["air_drag_damping"] = drag.tolist()
    out["fieldkit"] = table("fieldkit.sysid.identify (VP output error; per-segment u0 v0 r0, bias, current; "
                            "segment sandwich, NW lag 1)", ours)
    print(f"runs with warnings: {ours['warn']}")
    if not args.no_naive:
        out["naive"] = table("naive baseline (plain least_squares, FD Jacobian, measured z0, s2 (J'J)^-1)", naive,
                             extra=False)
        ratio = np.median(naive["time"]) / np.median(ours["time"])
        print(f"\nfit time naive / fieldkit (median): {ratio:.2f}")
        emit("identify, fit time (median)", f"{np.median(ours['time']):.3f} s",
             f"naive least_squares {np.median(naive['time']):.3f} s", float(ratio), "-")
        out["time_ratio_naive_over_fieldkit"] = float(ratio)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
