"""The field comparison across a campaign's runs, and the boat's parameters trended over the days.

**Unadjusted difference.** The mean over the runs of controller B minus the
mean over the runs of controller A, of the field-window MAE and effort
(t ≥ 15 s, DESIGN §6), with a percentile bootstrap 95 % interval over runs
(runs resampled with replacement within each controller, seeded).

**Adjusted for the water.** Runs under different controllers met different
water: a controller flown on the rough days looks worse than it is. The
adjusted difference is the coefficient of the controller in an ordinary
least-squares regression of the run's metric on an intercept, an indicator of
controller B and the run's disturbance level (RMS of the reconstructed
horizontal force, ``disturbance_rms_n``): the difference at equal disturbance.
Its 95 % interval uses heteroskedasticity-robust (HC1) standard errors and a
Student t with n − 3 degrees of freedom. Runs without a disturbance level (no
thrust logged) take part in the unadjusted difference only; the counts are
reported.

**Counterfactual vs closure replay** (with ``counterfactuals``, see
:mod:`fieldkit.catalog.counterfactual`): issue 18's definition of "vs". Each
run that logged thrust is replayed twice with the same model on its own
reconstructed water: the other controller, and the controller that flew (the
closure replay). The paired difference B − A of a run is the replay of B
minus the replay of A, one of them the closure replay; the estimate is their
mean over runs with a Student t 95 % interval (n − 1 degrees of freedom).
Water and model are the same on both sides of each difference, so the
model's own error (the closure error) cancels instead of entering the
difference; the verdict reads this interval when there is one. Beside it,
labelled **observed vs replay** (``vs_log``), the same pairing with the
observed metric of the controller that flew in place of its closure replay:
it carries each run's closure error (replay against log).

**Trend.** Each identified parameter against the run's time (days since the
first identified run): a least-squares line, every run weighing the same,
whose slope has a Student t 95 % interval with n − 2 degrees of freedom from
the residuals' scatter. A slope whose interval excludes zero is a finding
("d11 rose 18 % over 3 days: hull fouling or payload?").
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from fieldkit.catalog.measure import PARAMS
from fieldkit.errors import FieldkitError

__all__ = ["CampaignError", "parameter_trends", "Trend", "Interval", "bootstrap_difference", "adjusted_difference", "parameter_trend", "compare_campaign",
           "CampaignResult", "ADJUSTMENT_METHOD", "BOOTSTRAP_REPS",
           "paired_difference", "COUNTERFACTUAL_METHOD", "OBSERVED_METHOD", "PAIRINGS"]

BOOTSTRAP_REPS = 4000
ADJUSTMENT_METHOD = ("OLS of the run's metric (t ≥ 15 s) on an intercept, an indicator of the second controller and "
                     "the run's disturbance level (RMS of the reconstructed horizontal force [N]); the controller's "
                     "coefficient with an HC1-robust Student-t 95 % interval (n − 3 degrees of freedom)")
COUNTERFACTUAL_METHOD = ("mean over runs of the paired difference of two replays with the same model on the run's "
                         "reconstructed water (t ≥ 15 s): the other controller minus the closure replay of the "
                         "controller that flew, signed B − A; Student-t 95 % interval (n − 1 degrees of freedom)")
OBSERVED_METHOD = ("mean over runs of the paired difference: the observed metric (t ≥ 15 s) of the controller that "
                   "flew and the replay of the other one on the run's reconstructed water, signed B − A; Student-t "
                   "95 % interval (n − 1 degrees of freedom); each pair carries its run's closure error")
#: The paired differences of :func:`paired_difference`: result key -> (baseline of the flown side, label, method).
PAIRINGS: dict[str, tuple[str, str, str]] = {
    "vs_closure": ("closure", "counterfactual vs closure replay", COUNTERFACTUAL_METHOD),
    "vs_log": ("observed", "observed vs replay", OBSERVED_METHOD)}
_METRICS = (("mae_field_m", "MAE", "m"), ("effort_field_n", "effort", "N"))


class CampaignError(FieldkitError):
    """A comparison that cannot be made: a controller without runs, too few runs for an interval."""


@dataclass(frozen=True)
class Interval:
    """An estimate with its 95 % interval and what it rests on."""

    estimate: float
    lo: float
    hi: float
    n: int
    method: str

    @property
    def excludes_zero(self) -> bool:
        return self.lo > 0 or self.hi < 0

    def holds(self, value: float) -> bool:
        return self.lo <= value <= self.hi

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "excludes_zero": self.excludes_zero}


def bootstrap_difference(a: Sequence[float], b: Sequence[float], reps: int = BOOTSTRAP_REPS,
                         seed: int = 0) -> Interval:
    """mean(b) − mean(a) with a percentile bootstrap 95 % interval (each group resampled on its own)."""
    xa, xb = np.asarray(a, float), np.asarray(b, float)
    if len(xa) < 2 or len(xb) < 2:
        raise CampaignError(f"a bootstrap interval needs at least two runs per controller, got {len(xa)} and "
                            f"{len(xb)}")
    rng = np.random.default_rng(seed)
    ia = rng.integers(0, len(xa), (reps, len(xa)))
    ib = rng.integers(0, len(xb), (reps, len(xb)))
    diffs = xb[ib].mean(axis=1) - xa[ia].mean(axis=1)
    lo, hi = np.quantile(diffs, [0.025, 0.975])
    return Interval(float(xb.mean() - xa.mean()), float(lo), float(hi), len(xa) + len(xb),
                    f"percentile bootstrap over runs, {reps} resamples, seed {seed}")


def adjusted_difference(y: Sequence[float], is_b: Sequence[bool], level: Sequence[float]) -> tuple[Interval, float]:
    """The controller coefficient of OLS ``y ~ 1 + is_b + level`` (HC1 interval) and the level's slope."""
    from scipy import stats

    Y = np.asarray(y, float)
    X = np.column_stack([np.ones(len(Y)), np.asarray(is_b, float), np.asarray(level, float)])
    n = len(Y)
    if n < 4 or X[:, 1].min() == X[:, 1].max():
        raise CampaignError(f"the adjusted difference needs runs of both controllers with a disturbance level "
                            f"(at least 4 in all), got {n}")
    xtx_inv = np.linalg.pinv(X.T @ X)
    beta = xtx_inv @ X.T @ Y
    resid = Y - X @ beta
    meat = (X * resid[:, None] ** 2).T @ X
    cov = xtx_inv @ meat @ xtx_inv * n / (n - 3)
    se = math.sqrt(max(cov[1, 1], 0.0))
    q = float(stats.t.ppf(0.975, n - 3))
    return Interval(float(beta[1]), float(beta[1] - q * se), float(beta[1] + q * se), n, ADJUSTMENT_METHOD), float(
        beta[2])


@dataclass(frozen=True)
class Trend:
    """One parameter's trend: the line through its per-run estimates against days since the first run."""

    name: str
    days: tuple[float, ...]
    values: tuple[float, ...]
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    run_ids: tuple[str, ...]
    slope_per_day: Interval
    intercept: float

    @property
    def change_pct(self) -> float:
        """Change of the fitted line over the campaign's span, in % of its value at the first run."""
        span = max(self.days) - min(self.days) if self.days else 0.0
        return 100.0 * self.slope_per_day.estimate * span / self.intercept if self.intercept else math.nan

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "days": list(self.days), "values": list(self.values), "lo": list(self.lo),
                "hi": list(self.hi), "run_ids": list(self.run_ids), "slope_per_day": self.slope_per_day.to_dict(),
                "intercept": self.intercept, "change_pct": self.change_pct}


def parameter_trend(name: str, days: Sequence[float], values: Sequence[float], lo: Sequence[float] = (),
                    hi: Sequence[float] = (), run_ids: Sequence[str] = ()) -> Trend:
    """Least-squares line of ``values`` against ``days`` with a Student t (n − 2) 95 % interval on the slope.

    Every run weighs the same: the standard errors of short identification runs
    are themselves unreliable (``identify`` warns of it below 12 segments), and
    weighting by them let a run with an understated error decide the slope (the
    no-drift intervals then held zero in 7 of 10 seeds; scripts/bench_catalog.py).
    The runs' own intervals are kept for the figure.
    """
    from scipy import stats

    x, y = np.asarray(days, float), np.asarray(values, float)
    n = len(x)
    if n < 3 or np.ptp(x) <= 0:
        raise CampaignError(f"a trend of {name} needs at least three identified runs at different times, got {n}")
    X = np.column_stack([np.ones(n), x])
    xtx_inv = np.linalg.inv(X.T @ X)
    beta = xtx_inv @ X.T @ y
    resid = y - X @ beta
    se = math.sqrt(float(np.sum(resid**2) / (n - 2)) * xtx_inv[1, 1])
    q = float(stats.t.ppf(0.975, n - 2))
    slope = Interval(float(beta[1]), float(beta[1] - q * se), float(beta[1] + q * se), n,
                     "ordinary least squares, Student t (n − 2)")
    return Trend(name, tuple(map(float, x)), tuple(map(float, y)), tuple(map(float, lo)), tuple(map(float, hi)),
                 tuple(run_ids), slope, float(beta[0]))


@dataclass(frozen=True)
class CampaignResult:
    """What ``fieldkit campaign`` found: per-run table, the two differences per metric, trends and findings."""

    controllers: tuple[str, str]
    runs: tuple[dict[str, Any], ...]
    unadjusted: dict[str, Interval]
    adjusted: dict[str, Interval]
    level_slope: dict[str, float]
    verdict: str
    notes: tuple[str, ...] = ()
    trends: tuple[Trend, ...] = ()
    findings: tuple[dict[str, str], ...] = ()
    seed: int = 0
    where: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    vs_closure: dict[str, Interval] = field(default_factory=dict)
    vs_log: dict[str, Interval] = field(default_factory=dict)
    counterfactuals: tuple[dict[str, Any], ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"controllers": list(self.controllers), "where": self.where, "seed": self.seed,
                "window": "t ≥ 15 s", "adjustment_method": ADJUSTMENT_METHOD,
                "unadjusted": {k: v.to_dict() for k, v in self.unadjusted.items()},
                "adjusted": {k: v.to_dict() for k, v in self.adjusted.items()},
                "vs_closure": {k: v.to_dict() for k, v in self.vs_closure.items()},
                "vs_log": {k: v.to_dict() for k, v in self.vs_log.items()},
                "counterfactuals": list(self.counterfactuals),
                "disturbance_slope": dict(self.level_slope), "verdict": self.verdict, "notes": list(self.notes),
                "trends": [t.to_dict() for t in self.trends], "findings": list(self.findings),
                "runs": [{k: (v.isoformat() if hasattr(v, "isoformat") else v) for k, v in r.items()}
                         for r in self.runs]}


_RUN_FIELDS = ("run_id", "source_path", "start_utc", "controller", "format", "duration_s", "mae_field_m",
               "effort_field_n", "disturbance_rms_n", "current_speed_mps", "findings_error", "findings_warning",
               "window_field", "import_dir")


def _verdict(a: str, b: str, adj: Interval | None, raw: Interval, combined: Interval | None = None) -> str:
    best = combined or adj or raw
    basis = ("on each run's own water (counterfactual vs closure replay)" if combined is not None else
             "at equal disturbance (adjusted)" if adj is not None else "unadjusted (no disturbance levels)")
    if not best.excludes_zero:
        return (f"no clear difference in MAE between {b} and {a} {basis}: {best.estimate:+.4f} m, 95 % interval "
                f"[{best.lo:+.4f}, {best.hi:+.4f}] m holds zero")
    word = "closer" if best.estimate < 0 else "less closely"
    return (f"{b} tracks {word} than {a} {basis}: MAE {best.estimate:+.4f} m, 95 % interval "
            f"[{best.lo:+.4f}, {best.hi:+.4f}] m")


def compare_campaign(rows: Sequence[Mapping[str, Any]], controllers: tuple[str, str], *, seed: int = 0,
                     trend: bool = False, all_rows: Sequence[Mapping[str, Any]] | None = None,
                     where: str | None = None, counterfactuals: Sequence[Mapping[str, Any]] | None = None
                     ) -> CampaignResult:
    """Compare ``controllers`` (A, B) over ``rows`` (catalog rows); with ``trend``, trend ``all_rows``' parameters.

    ``counterfactuals`` (:func:`fieldkit.catalog.counterfactual.replay_counterfactuals` of these runs) add the
    paired differences of :data:`PAIRINGS`: the counterfactual vs the closure replay, which the verdict then
    reads, and the observed run vs the replay of the other controller.
    """
    a, b = controllers
    runs: list[dict[str, Any]] = [{k: r.get(k) for k in _RUN_FIELDS} for r in rows if r.get("controller") in controllers and not r.get(
        "error") and r.get("mae_field_m") is not None]
    for name in controllers:
        if not any(r["controller"] == name for r in runs):
            there = sorted({str(r.get("controller")) for r in rows})
            raise CampaignError(f"no measured run of controller {name!r} in the selection (controllers there: "
                                f"{', '.join(there) or 'none'})")
    unadjusted: dict[str, Interval] = {}
    adjusted: dict[str, Interval] = {}
    slopes: dict[str, float] = {}
    notes: list[str] = []
    for key, label, _unit in _METRICS:
        have = [r for r in runs if r[key] is not None]
        xa = [float(r[key]) for r in have if r["controller"] == a]
        xb = [float(r[key]) for r in have if r["controller"] == b]
        try:
            unadjusted[key] = bootstrap_difference(xa, xb, seed=seed)
        except CampaignError as err:
            notes.append(f"{label}: {err}")
            continue
        levelled = [r for r in have if r["disturbance_rms_n"] is not None]
        if len(levelled) < len(have):
            notes.append(f"{label}: {len(have) - len(levelled)} of {len(have)} runs have no disturbance level (no "
                         "thrust logged) and are left out of the adjusted difference")
        try:
            adjusted[key], slopes[key] = adjusted_difference([float(r[key]) for r in levelled],
                                                             [r["controller"] == b for r in levelled],
                                                             [float(r["disturbance_rms_n"]) for r in levelled])
        except CampaignError as err:
            notes.append(f"{label}: {err}")
    if "mae_field_m" not in unadjusted:
        raise CampaignError("; ".join(notes))
    paired = _paired(runs, counterfactuals, (a, b), notes) if counterfactuals is not None else {}
    vs_closure, vs_log = paired.get("vs_closure", {}), paired.get("vs_log", {})
    verdict = _verdict(a, b, adjusted.get("mae_field_m"), unadjusted["mae_field_m"], vs_closure.get("mae_field_m"))
    trends, findings = parameter_trends(all_rows if all_rows is not None else rows, notes) if trend else ((), ())
    return CampaignResult((a, b), tuple(runs), unadjusted, adjusted, slopes, verdict, tuple(notes), trends,
                          findings, seed, where, vs_closure=vs_closure, vs_log=vs_log,
                          counterfactuals=tuple(dict(c) for c in counterfactuals or ()))


def _paired(runs: Sequence[Mapping[str, Any]], counterfactuals: Sequence[Mapping[str, Any]],
            controllers: tuple[str, str], notes: list[str]) -> dict[str, dict[str, Interval]]:
    out: dict[str, dict[str, Interval]] = {kind: {} for kind in PAIRINGS}
    failed = [c for c in counterfactuals if c.get("error")]
    if failed:
        notes.append(f"counterfactual: {len(failed)} run(s) could not be replayed ({failed[0]['error']})")
    for kind, (baseline, shown, _method) in PAIRINGS.items():
        for key, label, _unit in _METRICS:
            try:
                out[kind][key] = paired_difference(runs, counterfactuals, controllers, key, baseline)[0]
            except CampaignError as err:
                notes.append(f"{label}, {shown}: {err}")
    for key, label, unit in _METRICS:
        note = _closure_note(runs, counterfactuals, controllers, key, out["vs_closure"].get(key), unit)
        if note:
            notes.append(f"{label}: {note}")
    return out


def _closure_note(runs: Sequence[Mapping[str, Any]], counterfactuals: Sequence[Mapping[str, Any]],
                  controllers: tuple[str, str], key: str, iv: Interval | None, unit: str) -> str | None:
    """How far each controller's closure replay is from its logged runs (mean), beside the interval's half-width:
    the replay's own error, which the paired intervals over runs do not contain."""
    cf = {c["run_id"]: c for c in counterfactuals if not c.get("error") and c.get(f"closure_{key}") is not None}
    parts = []
    for name in controllers:
        errs = [float(cf[r["run_id"]][f"closure_{key}"]) - float(r[key]) for r in runs
                if r["controller"] == name and r["run_id"] in cf and r.get(key) is not None]
        if errs:
            parts.append(f"{float(np.mean(errs)):+.3g} {unit} on {name}'s {len(errs)} runs")
    if not parts or iv is None:
        return None
    return (f"the closure replay differs from the log by {', '.join(parts)} (mean); the counterfactual's 95 % "
            f"interval (±{(iv.hi - iv.lo) / 2:.3g} {unit}) is over runs and does not contain the replay's own error")


def parameter_trends(rows: Sequence[Mapping[str, Any]], notes: list[str] | None = None
                     ) -> tuple[tuple[Trend, ...], tuple[dict, ...]]:
    """The trend of every identified parameter over ``rows`` (catalog rows) and a finding per significant one.

    Why a trend could not be made is appended to ``notes``.
    """
    notes = [] if notes is None else notes
    ident = [r for r in rows if r.get("identified") and r.get("start_utc") is not None and not r.get("error")]
    if not ident:
        notes.append("trend: no identified run (identification runs excite every axis; tracking runs do not)")
        return (), ()
    t0 = min(r["start_utc"] for r in ident)
    trends, findings = [], []
    for p in PARAMS:
        have = [r for r in ident if r.get(p) is not None]
        try:
            tr = parameter_trend(p, [(r["start_utc"] - t0).total_seconds() / 86400 for r in have],
                                 [r[p] for r in have], [r[f"{p}_lo"] for r in have],
                                 [r[f"{p}_hi"] for r in have], [r["run_id"] for r in have])
        except CampaignError as err:
            notes.append(f"trend: {err}")
            continue
        trends.append(tr)
        if tr.slope_per_day.excludes_zero:
            span = max(tr.days) - min(tr.days)
            word = "rose" if tr.slope_per_day.estimate > 0 else "fell"
            why = "hull fouling or payload?" if p.startswith("d") else "payload or ballast change?"
            findings.append({"severity": "warning", "kind": "parameter-trend", "topic": p,
                             "detail": f"{p} {word} {abs(tr.change_pct):.0f} % over {span:.1f} days: {why} (slope "
                                       f"{tr.slope_per_day.estimate:+.3g}/day, 95 % interval "
                                       f"[{tr.slope_per_day.lo:+.3g}, {tr.slope_per_day.hi:+.3g}], "
                                       f"{tr.slope_per_day.n} runs)"})
    return tuple(trends), tuple(findings)


def paired_difference(runs: Sequence[Mapping[str, Any]], counterfactuals: Sequence[Mapping[str, Any]],
                      controllers: tuple[str, str], key: str, baseline: str = "closure"
                      ) -> tuple[Interval, tuple[float, ...]]:
    """B − A of ``key`` over the runs with a counterfactual replay: the :class:`Interval` and the per-run paired
    differences (in the order of ``runs``).

    The other controller's side is always its replay (``counterfactual[key]``); the side of the controller that
    flew is its closure replay (``counterfactual["closure_" + key]``, ``baseline="closure"``: the counterfactual
    "vs" of issue 18, same model and water on both sides) or the run's observed metric (``"observed"``).
    """
    from scipy import stats

    if baseline not in ("closure", "observed"):
        raise CampaignError(f"the baseline of a paired difference is 'closure' or 'observed', got {baseline!r}")
    a, b = controllers
    flown_key = f"closure_{key}" if baseline == "closure" else None
    cf = {c["run_id"]: c for c in counterfactuals if not c.get("error") and c.get(key) is not None
          and (flown_key is None or c.get(flown_key) is not None)}
    diffs = []
    for r in runs:
        c = cf.get(r["run_id"])
        if c is None or r.get(key) is None:
            continue
        flown, other = float(r[key] if flown_key is None else c[flown_key]), float(c[key])
        diffs.append(flown - other if r["controller"] == b else other - flown)
    n = len(diffs)
    if n < 2:
        raise CampaignError(f"the paired difference needs at least two runs with a counterfactual replay, got {n}")
    d = np.asarray(diffs)
    half = float(stats.t.ppf(0.975, n - 1)) * float(d.std(ddof=1)) / math.sqrt(n)
    mean = float(d.mean())
    method = COUNTERFACTUAL_METHOD if flown_key else OBSERVED_METHOD
    return Interval(mean, mean - half, mean + half, n, method), tuple(map(float, d))
