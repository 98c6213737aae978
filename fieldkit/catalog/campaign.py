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

**Counterfactual** (with ``counterfactuals``, see :mod:`fieldkit.catalog.counterfactual` and
:mod:`fieldkit.catalog.paired`): each run that logged thrust is replayed with
the same model on its own reconstructed water under the other controller and
under the one that flew (the closure replay). The headline, which the verdict
reads, is the **calibrated counterfactual**: each run's observed metric
against the other controller's replay, that replay corrected by the other
controller's mean closure error over the runs it flew, with the corrections'
uncertainty in the interval. Beside it, labelled, **observed vs replay**
(``vs_log``) and **counterfactual vs closure replay** (``vs_closure``); why the
headline is the calibrated one is :data:`~fieldkit.catalog.paired.HEADLINE_REASON`,
in the result and the report.

**Trend.** Each identified parameter against the run's time (days since the
first identified run): a least-squares line, every run weighing the same,
whose slope has a Student t 95 % interval with n − 2 degrees of freedom from
the residuals' scatter. A slope whose interval excludes zero is a finding
("d11 rose 18 % over 3 days: hull fouling or payload?").
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fieldkit.catalog.interval import CampaignError, Interval
from fieldkit.catalog.measure import PARAMS
from fieldkit.catalog.paired import (
    CALIBRATED_METHOD,
    COUNTERFACTUAL_METHOD,
    HEADLINE,
    HEADLINE_REASON,
    OBSERVED_METHOD,
    PAIRINGS,
    calibrated_difference,
    paired_difference,
    paired_differences,
)

__all__ = ["CampaignError", "parameter_trends", "Trend", "Interval", "bootstrap_difference", "adjusted_difference", "parameter_trend", "compare_campaign",
           "CampaignResult", "ADJUSTMENT_METHOD", "BOOTSTRAP_REPS",
           "paired_difference", "calibrated_difference", "COUNTERFACTUAL_METHOD", "OBSERVED_METHOD",
           "CALIBRATED_METHOD", "PAIRINGS", "HEADLINE", "HEADLINE_REASON"]

BOOTSTRAP_REPS = 4000
ADJUSTMENT_METHOD = ("OLS of the run's metric (t ≥ 15 s) on an intercept, an indicator of the second controller and "
                     "the run's disturbance level (RMS of the reconstructed horizontal force [N]); the controller's "
                     "coefficient with an HC1-robust Student-t 95 % interval (n − 3 degrees of freedom)")
_METRICS = (("mae_field_m", "MAE", "m"), ("effort_field_n", "effort", "N"))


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


#: What the verdict reads when there is no calibrated counterfactual, in order of preference, and why.
_FALLBACK_REASONS = {
    "vs_log": "no calibrated counterfactual (see the notes): observed vs replay, the pairing with one replay in each "
              "difference, is the headline",
    "adjusted": "no counterfactual replays (`--counterfactual` adds them): the difference at equal disturbance "
                "level is the headline",
    "unadjusted": "no disturbance level: the unadjusted difference is the headline"}
_BASIS = {"calibrated": "on each run's own water (calibrated counterfactual)",
          "vs_log": "on each run's own water (observed vs replay)", "adjusted": "at equal disturbance (adjusted)",
          "unadjusted": "unadjusted (no disturbance levels)"}


@dataclass(frozen=True)
class CampaignResult:
    """What ``fieldkit campaign`` found: per-run table, the differences per metric, trends and findings.

    ``headline`` names the differences the verdict reads (``calibrated``, ``vs_log``, ``adjusted`` or
    ``unadjusted``, the first available); :attr:`headline_reason` says why.
    """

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
    calibrated: dict[str, Interval] = field(default_factory=dict)
    headline: str = "unadjusted"

    @property
    def headline_reason(self) -> str:
        return HEADLINE_REASON if self.headline == HEADLINE else _FALLBACK_REASONS[self.headline]

    @property
    def headline_label(self) -> str:
        return PAIRINGS[self.headline][1] if self.headline in PAIRINGS else self.headline

    def to_dict(self) -> dict[str, Any]:
        head: dict[str, Interval] = getattr(self, self.headline)
        return {"controllers": list(self.controllers), "where": self.where, "seed": self.seed,
                "window": "t ≥ 15 s", "adjustment_method": ADJUSTMENT_METHOD,
                "headline": {"kind": self.headline, "label": self.headline_label, "why": self.headline_reason,
                             **{k: v.to_dict() for k, v in head.items()}},
                "unadjusted": {k: v.to_dict() for k, v in self.unadjusted.items()},
                "adjusted": {k: v.to_dict() for k, v in self.adjusted.items()},
                **{kind: {k: v.to_dict() for k, v in getattr(self, kind).items()} for kind in PAIRINGS},
                "counterfactuals": list(self.counterfactuals),
                "disturbance_slope": dict(self.level_slope), "verdict": self.verdict, "notes": list(self.notes),
                "trends": [t.to_dict() for t in self.trends], "findings": list(self.findings),
                "runs": [{k: (v.isoformat() if hasattr(v, "isoformat") else v) for k, v in r.items()}
                         for r in self.runs]}


_RUN_FIELDS = ("run_id", "source_path", "start_utc", "controller", "format", "duration_s", "mae_field_m",
               "effort_field_n", "disturbance_rms_n", "current_speed_mps", "findings_error", "findings_warning",
               "window_field", "import_dir")


def _verdict(a: str, b: str, kind: str, best: Interval) -> str:
    basis = _BASIS[kind]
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
    paired differences of :data:`PAIRINGS`: the calibrated counterfactual, which the verdict then reads, and
    beside it observed vs replay and counterfactual vs closure replay.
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
    paired = paired_differences(runs, counterfactuals, (a, b), notes) if counterfactuals is not None else {}
    tables = {**{kind: paired.get(kind, {}) for kind in PAIRINGS}, "adjusted": adjusted, "unadjusted": unadjusted}
    headline = next(k for k in (HEADLINE, "vs_log", "adjusted", "unadjusted") if "mae_field_m" in tables[k])
    verdict = _verdict(a, b, headline, tables[headline]["mae_field_m"])
    trends, findings = parameter_trends(all_rows if all_rows is not None else rows, notes) if trend else ((), ())
    return CampaignResult((a, b), tuple(runs), unadjusted, adjusted, slopes, verdict, tuple(notes), trends,
                          findings, seed, where, vs_closure=tables["vs_closure"], vs_log=tables["vs_log"],
                          counterfactuals=tuple(dict(c) for c in counterfactuals or ()),
                          calibrated=tables["calibrated"], headline=headline)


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
