#!/usr/bin/env python3
"""Benchmark and truth check of the catalog and `fieldkit campaign`, all measured in this one run.

1. `catalog add` of a synthetic campaign (scripts/make_campaign.py; 100-s runs, four formats mixed) into a fresh
   catalog on one worker (in this process) and on two worker processes: seconds per run and the speed-up;
   adding one new run to the catalog of the others; re-adding every unchanged run (hash check only); where the
   time goes (the hashing, when the rows arrived, the CPU of this process and of the workers).
2. A query over all samples of all runs (the 95th-percentile position error of every run), best of three.
3. The comparison against the campaign's truth (both controllers simulated on every run's water): does the
   water-adjusted 95 % interval hold the true effect, and what does the unadjusted difference say beside it.
4. The d11 trend: on the campaign (drift +10 %/day) its 95 % interval should exclude zero; on `--null-seeds`
   campaigns of identification runs without drift it should include zero (the share is printed).

    python scripts/bench_catalog.py --campaign /tmp/campaign          # a campaign written by make_campaign.py
    python scripts/bench_catalog.py --runs 24 --days 3 --null-seeds 10
    python scripts/bench_catalog.py --null-only --null-seeds 10       # the no-drift trend check alone
    python scripts/bench_catalog.py --null-direct 100 --null-out tests/data/d11_no_drift.json   # its coverage
    python scripts/bench_catalog.py --campaign /tmp/campaign --catalog trials.duckdb --counterfactual
    python scripts/bench_catalog.py --campaign /tmp/c200 --work /tmp/c200-work   # keep the two catalogs

`--null-direct N` writes N no-drift campaigns run by run (simulate, write the MCAP with the campaign's odometry
noise, read it back, identify: the catalog's own steps, without a catalog) and prints how often the d11 trend
interval holds zero; the per-run estimates go to `--null-out` (the test of the interval's coverage reads them).
`--counterfactual` adds the paired differences (each run's replay of the other controller against its closure
replay, and against the observed run; 2 workers).
`--water-check` (with `--campaign`) simulates every tracking run under both controllers on its water: does the level
depend on the controller, and does a regression on the water recover the true effect from the simulation's metrics?

The machine's load is printed with the figures: on a shared 2-core machine they move with it.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fieldkit.catalog.campaign import PAIRINGS, compare_campaign, parameter_trends  # noqa: E402
from fieldkit.catalog.counterfactual import replay_counterfactuals  # noqa: E402
from fieldkit.catalog.db import add_runs, list_runs, query  # noqa: E402
from fieldkit.catalog.synthetic import CAMPAIGN_FILE, CampaignSpec, make_campaign  # noqa: E402

P95 = ("SELECT run_id, quantile_cont(sqrt((x - reference_x)^2 + (y - reference_y)^2), 0.95) AS p95, count(*) AS n "
       "FROM samples GROUP BY run_id")


def _paths(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.name.startswith("run"))


def _timed(fn: object, *args: object, **kw: object) -> tuple[object, float]:
    start = time.perf_counter()
    out = fn(*args, **kw)  # type: ignore[operator]
    return out, time.perf_counter() - start


def _load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def _cpu() -> float:
    """CPU seconds of this process and of its finished children (the pool's workers, once shut down)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


class _Arrivals:
    """When each row of an add was committed (the progress callback), from the call's start."""

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.times: list[float] = []

    def __call__(self, done: int, total: int) -> None:
        self.times.append(time.perf_counter() - self.start)

    def summary(self, wall: float) -> str:
        t = self.times
        if len(t) < 10:
            return f"{len(t)} rows"
        lo, hi = len(t) // 10, len(t) - len(t) // 10
        rate = (hi - lo) / (t[hi - 1] - t[lo - 1])
        return (f"first row {t[0]:.1f} s, second {t[1]:.1f} s; rows {lo}-{hi} at {rate:.2f} rows/s; "
                f"last {len(t) - hi} rows {t[-1] - t[hi - 1]:.1f} s; after the last row {wall - t[-1]:.1f} s")


def _add(paths: list[Path], db: Path, workers: int) -> tuple[float, float, float, _Arrivals]:
    """One timed add: wall, CPU of this process, CPU of its (finished) children, row arrivals."""
    me0, kids0 = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    arrivals = _Arrivals()
    add_runs(paths, db, workers=workers, progress=arrivals)
    wall = time.perf_counter() - arrivals.start
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return (wall, me.ru_utime + me.ru_stime - me0.ru_utime - me0.ru_stime,
            kids.ru_utime + kids.ru_stime - kids0.ru_utime - kids0.ru_stime, arrivals)


def bench_add(folder: Path, work: Path, counterfactual: bool = False, saved: Path | None = None) -> None:
    paths = _paths(folder)
    n = len(paths)
    from fieldkit.catalog.measure import content_hash

    _, t_hash = _timed(lambda: [content_hash(p) for p in paths])
    one = work / "one" / "trials.duckdb"
    one.parent.mkdir()
    t_first, me1, kids1, arr1 = _add(paths[:-1], one, 1)
    _, t_new = _timed(add_runs, paths[-1:], one, workers=1)
    two = work / "two" / "trials.duckdb"
    two.parent.mkdir()
    t_two, me2, kids2, arr2 = _add(paths, two, 2)
    again, t_again = _timed(add_runs, paths, one, workers=1)
    assert not again.added  # type: ignore[attr-defined]
    t_one = t_first + t_new
    c1, c2 = me1 + kids1, me2 + kids2
    print(f"catalog add, {n} runs ({folder}; load average {_load()}):")
    print(f"  1 worker (in process):  {t_one:8.1f} s  = {t_one / n:.2f} s per run  (target <= 3 s); "
          f"CPU {c1:.1f} s = {c1 / t_first:.2f} cores busy")
    print(f"  2 worker processes:     {t_two:8.1f} s  = {t_two / n:.2f} s per run; speed-up {t_one / t_two:.2f}x "
          f"(target >= 1.7x); CPU {c2:.1f} s = {c2 / t_two:.2f} cores busy")
    print(f"  where the time goes: hashing all {n} recordings {t_hash:.2f} s (both adds, in this process); "
          f"1 worker: {arr1.summary(t_first)}")
    print(f"    2 workers: {arr2.summary(t_two)}; CPU of this process {me2:.1f} s (hashes, the rows' "
          f"transactions), of the workers {kids2:.1f} s (1 worker: {c1:.1f} s in all)")
    print(f"  adding 1 new run:       {t_new:8.2f} s  (target <= 3 s)")
    print(f"  re-adding {n} unchanged: {t_again:8.2f} s  (hash check only; target <= 10 s for 200)")
    best = min(_timed(query, one, P95)[1] for _ in range(3))
    (_, rows) = query(one, "SELECT count(*) FROM samples")
    print(f"  p95 error per run over all samples ({rows[0][0]} rows): {best * 1000:.0f} ms (best of 3; target <= 1 s "
          "for ~200 k rows)")
    truth(folder, one, counterfactual, saved)


def _replays(res: object, controllers: tuple[str, str], catalog: Path, saved: Path | None) -> list[dict]:
    """Each run's counterfactual replays: read from ``saved`` when it exists, else replayed (2 workers) and written
    there, so the statistics can be checked again without replaying."""
    if saved is not None and saved.is_file():
        cf = json.loads(saved.read_text())["replays"]
        print(f"  {len(cf)} counterfactual replays read from {saved}")
        return cf
    cf, t_cf = _timed(replay_counterfactuals, res.runs, controllers, catalog, workers=2)  # type: ignore[attr-defined]
    print(f"  {len(cf)} counterfactual replays (the other controller on each run's water), 2 workers: "  # type: ignore[arg-type]
          f"{t_cf:.0f} s (load average {_load()})")
    if saved is not None:
        saved.write_text(json.dumps({"catalog": str(catalog), "replays": cf}, indent=0) + "\n")
    return cf  # type: ignore[return-value]


def truth(folder: Path, catalog: Path, counterfactual: bool = False, saved: Path | None = None) -> None:
    manifest = json.loads((folder / CAMPAIGN_FILE).read_text())
    a, b = manifest["spec"]["controllers"]
    res = compare_campaign(list_runs(catalog), (a, b), trend=True)
    if counterfactual:
        cf = _replays(res, (a, b), catalog, saved)
        res = compare_campaign(list_runs(catalog), (a, b), trend=True, counterfactuals=cf)
    true = manifest["true_effect"]
    print(f"comparison {b} − {a}, t ≥ 15 s (truth: both controllers simulated on every run's water):")
    for key, tkey in (("mae_field_m", "mae_m"), ("effort_field_n", "effort_n")):
        adj, raw = res.adjusted.get(key), res.unadjusted.get(key)
        if adj is None or raw is None:
            print(f"  {key}: not enough runs ({'; '.join(res.notes)})")
            continue
        for kind, (_, label, _method) in PAIRINGS.items():
            comb = getattr(res, kind).get(key)
            if comb is not None:
                print(f"  {key}: truth {true[tkey]:+.4f}; {label} {comb.estimate:+.4f} [{comb.lo:+.4f}, "
                      f"{comb.hi:+.4f}] over {comb.n} runs holds the truth: {comb.holds(true[tkey])}")
        print(f"  {key}: truth {true[tkey]:+.4f}; adjusted {adj.estimate:+.4f} [{adj.lo:+.4f}, {adj.hi:+.4f}] "
              f"holds the truth: {adj.holds(true[tkey])}; unadjusted {raw.estimate:+.4f} [{raw.lo:+.4f}, "
              f"{raw.hi:+.4f}] holds it: {raw.holds(true[tkey])}")
    if counterfactual:
        replay_errors(manifest, res, cf)
    d11 = next((t for t in res.trends if t.name == "d11"), None)
    if d11 is not None:
        s = d11.slope_per_day
        print(f"  d11 trend (true slope {manifest['d11']['slope_per_day']:+.3f}/day): {s.estimate:+.3f} "
              f"[{s.lo:+.3f}, {s.hi:+.3f}]/day over {s.n} identified runs; excludes zero: {s.excludes_zero}")


def replay_errors(manifest: dict, res: object, cf: list[dict]) -> None:
    """The calibration's assumption, checked against the truth: each controller's replay error (replay minus that
    controller simulated on the run's water) on the runs it flew (its closure replay) and on the runs it did not
    (the counterfactual), over the complete runs (a truncated bag's window ends early, the truth's does not)."""
    import numpy as np

    plans = {p["name"]: p for p in manifest["runs"]}
    name_of = {r["run_id"]: Path(r["source_path"]).name.split(".")[0] for r in res.runs}  # type: ignore[attr-defined]
    print("  replay error against the truth (replay − that controller simulated on the run's water; complete runs):")
    for key, tkey in (("mae_field_m", "mae_m"), ("effort_field_n", "effort_n")):
        for c in manifest["spec"]["controllers"]:
            own, other = [], []
            for r in cf:
                p = plans[name_of[r["run_id"]]]
                if r.get("error") or p["truncated"] or r.get(key) is None:
                    continue
                if r["flown"] == c:
                    own.append(r[f"closure_{key}"] - p["truth"][c][tkey])
                else:
                    other.append(r[key] - p["truth"][c][tkey])
            if own and other:
                se = np.hypot(np.std(own, ddof=1) / np.sqrt(len(own)), np.std(other, ddof=1) / np.sqrt(len(other)))
                print(f"    {key} of {c}: on its {len(own)} runs (closure) {np.mean(own):+.4f}, on the other "
                      f"{len(other)} (counterfactual) {np.mean(other):+.4f}; difference {np.mean(other) - np.mean(own):+.4f} "
                      f"(standard error {se:.4f})")


def null_trends(seeds: int, work: Path, duration_s: float) -> None:
    """Campaigns of identification runs with no drift: how often does the d11 interval hold zero?"""
    holds = 0
    for seed in range(seeds):
        folder = work / f"null{seed}"
        spec = CampaignSpec(runs=6, days=3, duration_s=duration_s, seed=1000 + seed, d11_drift_per_day=0.0,
                            ident_every=1, truncate=False, split=False)
        make_campaign(folder, spec)
        db = work / f"null{seed}.duckdb"
        add_runs(_paths(folder), db, workers=2)
        trend = next(t for t in parameter_trends(list_runs(db))[0] if t.name == "d11")
        holds += not trend.slope_per_day.excludes_zero
        s = trend.slope_per_day
        print(f"  no drift, seed {1000 + seed}: d11 slope {s.estimate:+.3f} [{s.lo:+.3f}, {s.hi:+.3f}]/day")
        shutil.rmtree(folder)
    print(f"no-drift d11 trend interval includes zero in {holds} of {seeds} seeds ({100 * holds / seeds:.0f} %; "
          "target >= 90 %)")


def null_direct(seeds: int, duration_s: float, out: Path | None) -> None:
    """No-drift campaigns (six identification runs over three days, d11 fixed at 6.0) run by run: each run
    simulated, written as an MCAP with the campaign's odometry noise, read back and identified."""
    from scipy import stats

    from fieldkit.catalog.campaign import parameter_trend
    from fieldkit.catalog.synthetic import ODOM_NOISE, _simulate, plan_campaign
    from fieldkit.io.importer import open_recording
    from fieldkit.io.writers import OdomNoise, write_recording
    from fieldkit.sysid import identify

    campaigns = []
    holds = 0
    with tempfile.TemporaryDirectory(prefix="fieldkit-null-") as tmp:
        for k in range(seeds):
            spec = CampaignSpec(runs=6, days=3, duration_s=duration_s, seed=1000 + k, d11_drift_per_day=0.0,
                                ident_every=1, truncate=False, split=False)
            days, d11 = [], []
            for plan in plan_campaign(spec):
                rec, _ = _simulate(plan, duration_s, spec.controllers)
                path = write_recording(rec.with_meta(t0_ns=plan.t0_ns), Path(tmp) / f"{plan.name}.mcap",
                                       format="mcap", odom_noise=OdomNoise(**ODOM_NOISE), seed=plan.seed)
                est = next(e for e in identify(open_recording(path)).estimates if e.name == "d11")
                path.unlink()
                days.append(plan.days_since_start)
                d11.append(est.value)
            s = parameter_trend("d11", days, d11).slope_per_day
            holds += not s.excludes_zero
            campaigns.append({"seed": 1000 + k, "days": days, "d11": d11})
            print(f"  no drift, seed {1000 + k}: d11 slope {s.estimate:+.3f} [{s.lo:+.3f}, {s.hi:+.3f}]/day",
                  flush=True)
    lo, hi = stats.beta.ppf(0.025, holds, seeds - holds + 1), stats.beta.ppf(0.975, holds + 1, seeds - holds)
    print(f"no-drift d11 trend interval (run by run) includes zero in {holds} of {seeds} seeds "
          f"({100 * holds / seeds:.0f} %, Clopper-Pearson 95 % [{100 * lo:.0f}, {100 * (hi if holds < seeds else 1):.0f}] %; "
          "target >= 90 %)")
    if out is not None:
        out.write_text(json.dumps({"what": "d11 estimates of no-drift campaigns (true d11 = 6.0), "
                                           "scripts/bench_catalog.py --null-direct", "duration_s": duration_s,
                                   "campaigns": campaigns}, indent=0) + "\n")


def null_summary(path: Path) -> None:
    """The coverage of the d11 trend interval over the no-drift campaigns of ``path`` (``--null-out``)."""
    from unittest import mock

    import numpy as np
    from scipy import stats

    from fieldkit.catalog.campaign import parameter_trend

    camps = json.loads(path.read_text())["campaigns"]
    n = len(camps)

    def held(days: list, d11: list) -> bool:
        return not parameter_trend("d11", days, d11).slope_per_day.excludes_zero

    k = sum(held(c["days"], c["d11"]) for c in camps)
    lo, hi = stats.beta.ppf(0.025, k, n - k + 1), stats.beta.ppf(0.975, k + 1, n - k) if k < n else 1.0
    print(f"no-drift d11 trend interval includes zero in {k} of {n} campaigns ({100 * k / n:.1f} %, Clopper-Pearson "
          f"95 % [{100 * lo:.1f}, {100 * hi:.1f}] %; target >= 90 %)")
    err = np.array([c["d11"] for c in camps]) - 6.0
    same_day = np.corrcoef(err[:, 0::2].ravel(), err[:, 1::2].ravel())[0, 1]
    print(f"  per-run error: mean {err.mean():+.3f}, sd {err.std(ddof=1):.3f}, Shapiro-Wilk p = "
          f"{stats.shapiro(err.ravel()).pvalue:.2f}; correlation of the two runs of a day {same_day:+.3f} "
          f"({err.size // 2} pairs)")
    drift = sum(parameter_trend("d11", c["days"], [v + 0.6 * d for v, d in zip(c["d11"], c["days"])])
                .slope_per_day.lo > 0 for c in camps)
    print(f"  the same campaigns with d11 +10 %/day (+0.6/day added): interval above zero in {drift} of {n}")
    rng = np.random.default_rng(19)
    draws = rng.choice(err.ravel() + 6.0, (2000, 6))
    cover = np.mean([held(camps[0]["days"], list(y)) for y in draws])
    print(f"  2000 campaigns of six runs drawn from all {err.size} estimates (seed 19): holds zero in {100 * cover:.1f} %")
    with mock.patch.object(stats.t, "ppf", lambda q, df: stats.norm.ppf(q)):
        kz = sum(held(c["days"], c["d11"]) for c in camps)
    print(f"  with a z quantile in place of Student t (n - 2): {kz} of {n}")


def water_check(folder: Path) -> None:
    """Does the disturbance level depend on the controller that flew, and can a regression on the water recover the
    true effort effect at all? Every tracking run of the campaign simulated under both controllers on its water."""
    import numpy as np

    from fieldkit.catalog.campaign import adjusted_difference
    from fieldkit.model.params import VesselParams
    from fieldkit.replay.reconstruct import logged_table, reconstruct_disturbance
    from fieldkit.sim import get_scenario, scenario_controller, simulate_many

    manifest = json.loads((folder / CAMPAIGN_FILE).read_text())
    a, b = manifest["spec"]["controllers"]
    plans = [p for p in manifest["runs"] if p["kind"] == "tracking"]
    levels = []
    for p in plans:
        params = VesselParams(d11=p["d11"])
        sc = get_scenario("paper", p["scale"])
        both = simulate_many([scenario_controller(n, params, sc) for n in (a, b)], sc, [p["seed"]] * 2,
                             params=params, duration_s=manifest["spec"]["duration_s"])
        lv = []
        for rec in both:
            tau = reconstruct_disturbance(rec, table=logged_table(rec))
            lv.append(float(np.sqrt(np.mean(tau["X"].to_numpy(float) ** 2 + tau["Y"].to_numpy(float) ** 2))))
        levels.append(lv)
    lev = np.array(levels)
    scale = np.array([p["scale"] for p in plans])
    flown_b = np.array([p["controller"] == b for p in plans])
    rel = np.abs(lev[:, 1] - lev[:, 0]) / lev[:, 0]
    print(f"level (RMS reconstructed force) of {len(plans)} tracking runs' water under {a} and under {b}: relative "
          f"difference median {np.median(rel):.1e}, max {rel.max():.1e}")
    flown = np.where(flown_b, lev[:, 1], lev[:, 0])
    for name, sel in ((a, ~flown_b), (b, flown_b)):
        k = np.polyfit(scale[sel], flown[sel], 1)
        print(f"  runs flown by {name} ({sel.sum()}): level = {k[0]:.2f} x scale {k[1]:+.2f} N")
    for key in ("effort_n", "mae_m"):
        ya = np.array([p["truth"][a][key] for p in plans])
        yb = np.array([p["truth"][b][key] for p in plans])
        y = np.where(flown_b, yb, ya)
        true = float(np.mean(yb - ya))
        k = np.polyfit(scale, yb - ya, 1)
        resid = ya - np.polyval(np.polyfit(scale, ya, 1), scale)
        print(f"{key}: true effect {true:+.4f}; {b} − {a} per run = {k[0]:+.3f} x scale {k[1]:+.3f}; {a}'s own "
              f"residual about its line in the scale: sd {resid.std(ddof=1):.3f}, mean on the runs {b} flew "
              f"{resid[flown_b].mean():+.3f}, on the runs {a} flew {resid[~flown_b].mean():+.3f}")
        for label, z in (("true scale", scale), ("level", flown)):
            iv, _ = adjusted_difference(y.tolist(), flown_b.tolist(), z.tolist())
            print(f"  regression on the {label}, the simulation's own metrics: {iv.estimate:+.4f} "
                  f"[{iv.lo:+.4f}, {iv.hi:+.4f}] holds the truth: {iv.holds(true)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--campaign", type=Path, help="an existing campaign folder (else one is written)")
    parser.add_argument("--runs", type=int, default=24)
    parser.add_argument("--days", type=int, default=3)
    parser.add_argument("--duration", type=float, default=100.0)
    parser.add_argument("--null-seeds", type=int, default=0, help="no-drift campaigns for the trend's coverage")
    parser.add_argument("--null-only", action="store_true", help="only the no-drift campaigns")
    parser.add_argument("--catalog", type=Path, help="with --campaign: only the truth check, on this catalog of it")
    parser.add_argument("--counterfactual", action="store_true", help="also the counterfactual vs closure replay and observed vs replay differences")
    parser.add_argument("--replays", type=Path, help="with --counterfactual: the replays' JSON file (read when it "
                        "exists, else written)")
    parser.add_argument("--null-direct", type=int, default=0, help="no-drift campaigns run by run (no catalog)")
    parser.add_argument("--null-out", type=Path, help="with --null-direct: write the per-run estimates here")
    parser.add_argument("--null-summary", type=Path, help="the coverage over the estimates of --null-out")
    parser.add_argument("--water-check", action="store_true", help="with --campaign: the level under both "
                        "controllers, and the regression on the simulation's own metrics")
    parser.add_argument("--work", type=Path, help="a new folder for the catalogs (kept; else a temporary one)")
    args = parser.parse_args()
    if args.water_check:
        water_check(args.campaign)
        return
    if args.null_summary:
        null_summary(args.null_summary)
        return
    if args.null_direct:
        null_direct(args.null_direct, args.duration, args.null_out)
        return
    with tempfile.TemporaryDirectory(prefix="fieldkit-bench-catalog-") as tmp:
        work = Path(tmp) if args.work is None else args.work
        work.mkdir(parents=True, exist_ok=True)
        folder = args.campaign
        if folder is None and not args.null_only:
            folder = work / "campaign"
            _, t = _timed(make_campaign, folder, CampaignSpec(runs=args.runs, days=args.days,
                                                              duration_s=args.duration))
            print(f"wrote a {args.runs}-run campaign in {t:.0f} s")
        if folder is not None and args.catalog is not None:
            truth(folder, args.catalog, args.counterfactual, args.replays)
        elif folder is not None:
            bench_add(folder, work, args.counterfactual, args.replays)
        if args.null_seeds:
            null_trends(args.null_seeds, work, args.duration)


if __name__ == "__main__":
    main()
