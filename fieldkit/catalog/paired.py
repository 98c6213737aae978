"""The campaign's paired differences from each run's counterfactual replays, and which of them is the headline.

Every compared run that logged thrust has three numbers of a metric (t ≥ 15 s;
:mod:`fieldkit.catalog.counterfactual`): ``y``, the *observed* metric of the
controller that flew; ``c``, its *closure replay* (the same controller
replayed with the model on the run's reconstructed water); and ``r``, the
*counterfactual* (the other controller replayed on the same water). A
replay's error against what that controller would really have done depends
on the controller replayed, so the three pairings differ in which error
stays in the difference B − A of a run:

- **calibrated** (the headline, :func:`calibrated_difference`): the observed
  metric against the other controller's replay, that replay corrected by the
  other controller's mean closure error ``c − y`` over the runs *it* flew.
  Each controller's replay error is measured where it flew and removed where
  it is replayed; the interval carries the uncertainty of both corrections.
  It assumes a controller's replay error is, on average, the same on the runs
  it flew and on those it did not;
- **observed vs replay** (``vs_log``): ``y`` against ``r``; every pair keeps the
  other controller's replay error;
- **counterfactual vs closure replay** (``vs_closure``, issue 18's "vs"): ``c``
  against ``r``; the model's error cancels only as far as it is the same for
  both controllers, and it is not (the closure errors per controller are in
  the comparison's notes).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from fieldkit.catalog.interval import CampaignError, Interval

__all__ = ["paired_difference", "calibrated_difference", "paired_differences", "PAIRINGS", "HEADLINE",
           "HEADLINE_REASON", "CALIBRATED_METHOD", "COUNTERFACTUAL_METHOD", "OBSERVED_METHOD"]

CALIBRATED_METHOD = ("mean over runs of the observed metric (t ≥ 15 s) of the controller that flew against the "
                     "replay of the other one on the run's reconstructed water, that replay corrected by the other "
                     "controller's mean closure error (its closure replay minus its observed metric, over the runs it "
                     "flew), signed B − A; Student-t 95 % interval with Welch–Satterthwaite degrees of freedom from "
                     "the scatter of the runs of each controller, the corrections' uncertainty included")
COUNTERFACTUAL_METHOD = ("mean over runs of the paired difference of two replays with the same model on the run's "
                         "reconstructed water (t ≥ 15 s): the other controller minus the closure replay of the "
                         "controller that flew, signed B − A; Student-t 95 % interval (n − 1 degrees of freedom)")
OBSERVED_METHOD = ("mean over runs of the paired difference: the observed metric (t ≥ 15 s) of the controller that "
                   "flew and the replay of the other one on the run's reconstructed water, signed B − A; Student-t "
                   "95 % interval (n − 1 degrees of freedom); each pair carries the other controller's replay error")
#: The paired differences: result key -> (the flown side, label, method); the first is the headline.
PAIRINGS: dict[str, tuple[str, str, str]] = {
    "calibrated": ("calibrated", "calibrated counterfactual", CALIBRATED_METHOD),
    "vs_log": ("observed", "observed vs replay", OBSERVED_METHOD),
    "vs_closure": ("closure", "counterfactual vs closure replay", COUNTERFACTUAL_METHOD)}
HEADLINE = "calibrated"
HEADLINE_REASON = (
    "The headline is the calibrated counterfactual. A run's difference needs what the other controller would have "
    "done on that water, which only a replay gives, and a replay's error depends on the controller replayed. Each "
    "controller's replay error is measured on the runs it flew (closure replay minus observed) and removed from its "
    "replays on the other runs, with that correction's uncertainty in the interval. Counterfactual vs closure replay "
    "cancels the error only as far as it is the same for both controllers; observed vs replay keeps the other "
    "controller's error in every pair. Both are shown beside it.")
_METRICS = (("mae_field_m", "MAE", "m"), ("effort_field_n", "effort", "N"))


def _pairs(runs: Sequence[Mapping[str, Any]], counterfactuals: Sequence[Mapping[str, Any]], key: str,
           closure: bool) -> list[tuple[Mapping[str, Any], float, float | None, float]]:
    """(run, observed, closure replay or None, the other controller's replay) of every run with a replay."""
    cf = {c["run_id"]: c for c in counterfactuals if not c.get("error") and c.get(key) is not None
          and (not closure or c.get(f"closure_{key}") is not None)}
    out = []
    for r in runs:
        c = cf.get(r["run_id"])
        if c is not None and r.get(key) is not None:
            out.append((r, float(r[key]), float(c[f"closure_{key}"]) if closure else None, float(c[key])))
    return out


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
    b = controllers[1]
    diffs = []
    for r, y, c, other in _pairs(runs, counterfactuals, key, baseline == "closure"):
        flown = y if c is None else c
        diffs.append(flown - other if r["controller"] == b else other - flown)
    n = len(diffs)
    if n < 2:
        raise CampaignError(f"the paired difference needs at least two runs with a counterfactual replay, got {n}")
    d = np.asarray(diffs)
    half = float(stats.t.ppf(0.975, n - 1)) * float(d.std(ddof=1)) / math.sqrt(n)
    mean = float(d.mean())
    method = COUNTERFACTUAL_METHOD if baseline == "closure" else OBSERVED_METHOD
    return Interval(mean, mean - half, mean + half, n, method), tuple(map(float, d))


def calibrated_difference(runs: Sequence[Mapping[str, Any]], counterfactuals: Sequence[Mapping[str, Any]],
                          controllers: tuple[str, str], key: str
                          ) -> tuple[Interval, tuple[float, ...], dict[str, float]]:
    """B − A of ``key``: each run's observed metric against the other controller's replay minus that controller's
    mean closure error; the :class:`Interval`, the per-run differences (in the order of ``runs``) and the
    correction of each controller (its mean closure replay minus observed over the runs it flew).

    With ``s`` a run's observed-vs-replay difference (signed B − A), ``e = c − y`` its closure error and
    ``μ_A``, ``μ_B`` the means of ``e`` over the runs each controller flew, a run flown by A gives ``s − μ_B`` and
    one flown by B ``s + μ_A``. Their mean is ``Σ z / n`` with ``z = s + (n_B / n_A) e`` on A's runs and
    ``z = s − (n_A / n_B) e`` on B's: the runs of each controller are independent draws of their ``z``, so the
    variance of the estimate is ``(n_A var(z_A) + n_B var(z_B)) / n²``, with Welch–Satterthwaite degrees of freedom.
    """
    from scipy import stats

    a, b = controllers
    pairs = _pairs(runs, counterfactuals, key, closure=True)
    is_b = np.array([r["controller"] == b for r, *_ in pairs], bool)
    n, n_b = len(pairs), int(is_b.sum())
    n_a = n - n_b
    if n_a < 2 or n_b < 2:
        raise CampaignError(f"the calibrated counterfactual needs at least two runs of each controller with a "
                            f"counterfactual and a closure replay, got {n_a} of {a} and {n_b} of {b}")
    y, c, r = (np.array([p[i] for p in pairs], float) for i in (1, 2, 3))
    s = np.where(is_b, y - r, r - y)
    e = c - y
    bias = {a: float(e[~is_b].mean()), b: float(e[is_b].mean())}
    per_run = np.where(is_b, s + bias[a], s - bias[b])
    z = np.where(is_b, s - n_a / n_b * e, s + n_b / n_a * e)
    var_a, var_b = n_a * float(z[~is_b].var(ddof=1)) / n**2, n_b * float(z[is_b].var(ddof=1)) / n**2
    var = var_a + var_b
    dof = var**2 / (var_a**2 / (n_a - 1) + var_b**2 / (n_b - 1)) if var > 0 else float(n - 2)
    half = float(stats.t.ppf(0.975, dof)) * math.sqrt(var)
    mean = float(z.mean())
    return Interval(mean, mean - half, mean + half, n, CALIBRATED_METHOD), tuple(map(float, per_run)), bias


def paired_differences(runs: Sequence[Mapping[str, Any]], counterfactuals: Sequence[Mapping[str, Any]],
                       controllers: tuple[str, str], notes: list[str]) -> dict[str, dict[str, Interval]]:
    """Every pairing of :data:`PAIRINGS` for both metrics (kind -> metric key -> interval); why one could not be
    made, and each controller's closure error (the calibration), are appended to ``notes``."""
    out: dict[str, dict[str, Interval]] = {kind: {} for kind in PAIRINGS}
    failed = [c for c in counterfactuals if c.get("error")]
    if failed:
        notes.append(f"counterfactual: {len(failed)} run(s) could not be replayed ({failed[0]['error']})")
    for key, label, unit in _METRICS:
        for kind, (baseline, shown, _method) in PAIRINGS.items():
            try:
                if kind == "calibrated":
                    out[kind][key], _, bias = calibrated_difference(runs, counterfactuals, controllers, key)
                    notes.append(_calibration_note(label, unit, bias, runs, counterfactuals, controllers, key))
                else:
                    out[kind][key] = paired_difference(runs, counterfactuals, controllers, key, baseline)[0]
            except CampaignError as err:
                notes.append(f"{label}, {shown}: {err}")
    return out


def _calibration_note(label: str, unit: str, bias: Mapping[str, float], runs: Sequence[Mapping[str, Any]],
                      counterfactuals: Sequence[Mapping[str, Any]], controllers: tuple[str, str], key: str) -> str:
    counts = {name: sum(r["controller"] == name for r, *_ in _pairs(runs, counterfactuals, key, closure=True))
              for name in controllers}
    parts = ", ".join(f"{bias[name]:+.3g} {unit} on {name}'s {counts[name]} runs" for name in controllers)
    return (f"{label}: the closure replay differs from the log by {parts} (mean); the calibrated counterfactual "
            "removes each controller's from its replays, counterfactual vs closure replay only their common part")
