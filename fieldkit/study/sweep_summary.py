"""The sweep's summary: how a controller compares with the baseline NMPC at the same water.

Controllers are compared *pairwise*: a candidate's run and the baseline's run
at the same (scale, seed) met the same disturbances, so their difference is
the controller's doing. Per pair

- MAE reduction  = 100 · (MAE_base − MAE_cand) / MAE_base   [%] (positive: the candidate tracks closer),
- effort increase = 100 · (E_cand − E_base) / E_base          [%] (positive: it spends more),

and the summary gives their means over all pairs (the paper's "average −17.82 %
MAE, +7.78 % effort" are these means with the opposite sign convention for
the MAE) and the fraction of pairs where the candidate's MAE is lower.

Every (scale, seed) pair of a sweep is its own disturbance realisation
(:func:`fieldkit.sim.realisation_seed`), so the pairs are independent samples
and the summary can say how sure it is: the count "lower MAE in k of n pairs"
with the two-sided sign-test p-value (binomial, p = ½ under "no
difference"), the 95 % t-interval of each mean over the n pairs and their
range, and, per seed (each seed its own sweep over the scales), the spread of
every figure over the seeds (:func:`spread`: mean, min, max, 95 % interval of
the mean).
Whether the advantage grows with the disturbance is the Spearman rank
correlation of the per-scale mean reduction with the scale (monotone, no
linearity assumed) with its p-value, plus the least-squares slope in
percentage points per unit of scale. Runs that failed (a stored ``error``)
or have no finite metrics take part in no pair.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["summarize", "pair_stats", "scale_trend", "spread", "sign_test_p", "spearman", "format_summary"]


def _ok(row: dict[str, Any]) -> bool:
    return not row.get("error") and all(math.isfinite(float(row.get(k, math.nan))) for k in ("mae_m", "effort_n"))


Row = dict[str, Any]


def _pairs(rows: Sequence[Row], baseline: str, candidate: str) -> list[tuple[float, Row, Row]]:
    """(scale, baseline row, candidate row) for every (scale, seed) where both ran without error."""
    base = {(r["scale"], r["seed"]): r for r in rows if r["controller"] == baseline and _ok(r)}
    return [(r["scale"], base[(r["scale"], r["seed"])], r) for r in rows
            if r["controller"] == candidate and _ok(r) and (r["scale"], r["seed"]) in base]


def spread(values: Sequence[float]) -> dict[str, Any]:
    """``n``, ``mean``, ``min``, ``max`` and the 95 % t-interval ``ci95`` of the mean of independent values.

    ``ci95`` is ``None`` below two values; with all values equal it is the point itself.
    """
    from scipy.special import stdtrit  # Student t quantile (scipy.stats costs a second to import)

    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], float)
    if not x.size:
        return {"n": 0, "mean": None, "min": None, "max": None, "ci95": None}
    mean = float(x.mean())
    ci = None
    if x.size >= 2:
        half = float(stdtrit(x.size - 1, 0.975) * x.std(ddof=1) / math.sqrt(x.size))
        ci = [mean - half, mean + half]
    return {"n": int(x.size), "mean": mean, "min": float(x.min()), "max": float(x.max()), "ci95": ci}


def sign_test_p(better: int, worse: int) -> float | None:
    """Two-sided sign-test p-value of ``better`` wins against ``worse`` losses (ties left out), exact binomial.

    ``scipy.stats.binomtest(better, n, 0.5).pvalue``: under p = ½ the distribution is symmetric, so the
    outcomes at most as likely as the one seen are the two tails beyond it, twice the smaller tail
    (``scipy.special.bdtr``, the binomial CDF; scipy.stats costs a second to import).
    """
    from scipy.special import bdtr

    n = better + worse
    return min(1.0, 2.0 * float(bdtr(min(better, worse), n, 0.5))) if n else None


def _ranks(x: Sequence[float] | np.ndarray) -> np.ndarray:
    """Ranks 1..n of ``x``, ties given their average rank (``scipy.stats.rankdata``'s default)."""
    a = np.asarray(x, float)
    order = np.argsort(a, kind="mergesort")
    where = np.empty(len(a), np.intp)
    where[order] = np.arange(len(a))
    s = a[order]
    new = np.r_[True, s[1:] != s[:-1]]
    group = np.cumsum(new)[where]
    bounds = np.r_[np.flatnonzero(new), len(a)]
    return 0.5 * (bounds[group] + bounds[group - 1] + 1)


def spearman(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray) -> tuple[float, float]:
    """Spearman's ρ of ``x`` and ``y`` and its two-sided p-value, as ``scipy.stats.spearmanr`` gives them.

    ρ is the correlation of the ranks; p is that of ``t = ρ √((n − 2) / (1 − ρ²))`` with n − 2 degrees of
    freedom (``scipy.special.stdtr``). Needs three or more values, neither set all equal.
    """
    from scipy.special import stdtr

    rx, ry = _ranks(x), _ranks(y)
    with np.errstate(invalid="ignore", divide="ignore"):  # a constant side: NaN, answered below
        rho = float(np.corrcoef(rx, ry)[0, 1])
    if not math.isfinite(rho):
        return math.nan, math.nan
    dof = len(rx) - 2
    t = rho * math.sqrt(dof / ((rho + 1.0) * (1.0 - rho))) if abs(rho) < 1 else math.inf
    return rho, float(2.0 * stdtr(dof, -abs(t)))


def pair_stats(rows: Sequence[dict[str, Any]], baseline: str, candidate: str) -> dict[str, Any]:
    """``candidate`` vs ``baseline`` over the independent pairs: means, their 95 % intervals, k of n, sign test.

    Keys: ``pairs``, ``mean_mae_reduction_pct``, ``mean_effort_increase_pct``,
    ``fraction_better``, ``better`` (pairs with the lower MAE), ``sign_test_p``,
    ``mae_reduction`` and ``effort_increase`` (:func:`spread` over the pairs).
    """
    pairs = _pairs(rows, baseline, candidate)
    if not pairs:
        return {"pairs": 0, "mean_mae_reduction_pct": None, "mean_effort_increase_pct": None,
                "fraction_better": None, "better": 0, "sign_test_p": None, "mae_reduction": spread([]),
                "effort_increase": spread([])}
    reduction = np.array([100.0 * (b["mae_m"] - c["mae_m"]) / b["mae_m"] for _, b, c in pairs])
    increase = np.array([100.0 * (c["effort_n"] - b["effort_n"]) / b["effort_n"] for _, b, c in pairs])
    better = int(sum(c["mae_m"] < b["mae_m"] for _, b, c in pairs))
    worse = int(sum(c["mae_m"] > b["mae_m"] for _, b, c in pairs))
    return {"pairs": len(pairs), "mean_mae_reduction_pct": float(reduction.mean()),
            "mean_effort_increase_pct": float(increase.mean()), "fraction_better": better / len(pairs),
            "better": better, "sign_test_p": sign_test_p(better, worse),
            "mae_reduction": spread(reduction.tolist()), "effort_increase": spread(increase.tolist())}


#: Figures of the summary whose spread over the seeds is reported (``seed_spread``).
SEED_FIGURES: tuple[str, ...] = ("mean_mae_reduction_pct", "mean_effort_increase_pct", "fraction_better",
                                 "spearman_rho", "slope_pct_per_scale")


def seed_spread(rows: Sequence[dict[str, Any]], baseline: str, candidate: str) -> dict[str, Any]:
    """Each seed's sweep over the scales summarised alone; :func:`spread` of each figure over the seeds."""
    seeds = sorted({int(r["seed"]) for r in rows})
    per_seed = []
    for seed in seeds:
        mine = [r for r in rows if int(r["seed"]) == seed]
        stats, trend = pair_stats(mine, baseline, candidate), scale_trend(mine, baseline, candidate)
        if stats["pairs"]:
            per_seed.append({**{k: stats[k] for k in SEED_FIGURES[:3]}, **{k: trend[k] for k in SEED_FIGURES[3:]}})
    return {"seeds": len(per_seed), **{k: spread([s[k] for s in per_seed]) for k in SEED_FIGURES}}


def scale_trend(rows: Sequence[dict[str, Any]], baseline: str, candidate: str) -> dict[str, Any]:
    """Does the MAE reduction grow with the scale? Spearman ρ, its p-value and the slope [% per unit scale].

    Seeds are averaged per scale first. ρ, p and the slope need at least
    three distinct scales (else ``None``); ``grows_with_scale`` is ρ > 0 with
    p < 0.05. ``pairs_spearman_rho`` and ``pairs_spearman_p`` are the same
    test over every independent (scale, seed) pair (``pairs`` of them), the
    more powerful one when several seeds were run. A rank correlation can be positive for a reduction that rises
    and then falls again, so the reduction at the smallest and the largest
    scale and the largest one (with its scale) are given too.
    """
    per_scale: dict[float, list[float]] = {}
    for scale, b, c in _pairs(rows, baseline, candidate):
        per_scale.setdefault(float(scale), []).append(100.0 * (b["mae_m"] - c["mae_m"]) / b["mae_m"])
    empty: dict[str, Any] = {"scales": len(per_scale), "pairs": sum(len(v) for v in per_scale.values()),
                             "pairs_spearman_rho": None, "pairs_spearman_p": None,
                             "spearman_rho": None, "spearman_p": None,
                             "slope_pct_per_scale": None, "grows_with_scale": None, "at_smallest_scale_pct": None,
                             "at_largest_scale_pct": None, "largest_pct": None, "scale_of_largest": None}
    if not per_scale:
        return empty
    scales = np.array(sorted(per_scale))
    reduction = np.array([np.mean(per_scale[s]) for s in scales])
    peak = int(np.argmax(reduction))
    empty.update(at_smallest_scale_pct=float(reduction[0]), at_largest_scale_pct=float(reduction[-1]),
                 largest_pct=float(reduction[peak]), scale_of_largest=float(scales[peak]))
    if len(per_scale) < 3:
        return empty
    slope = float(np.polyfit(scales, reduction, 1)[0])
    if np.ptp(reduction) == 0:
        return {**empty, "slope_pct_per_scale": slope, "grows_with_scale": False}
    every_scale = [scale for scale in scales for _ in per_scale[scale]]
    every_reduction = [red for scale in scales for red in per_scale[scale]]
    if len(every_reduction) > len(scales) and np.ptp(every_reduction) > 0:
        rho_all, p_all = spearman(every_scale, every_reduction)
        empty.update(pairs_spearman_rho=float(rho_all), pairs_spearman_p=float(p_all))
    rho, p = spearman(scales, reduction)
    return {**empty, "spearman_rho": float(rho), "spearman_p": float(p), "slope_pct_per_scale": slope,
            "grows_with_scale": bool(rho > 0 and p < 0.05)}


def summarize(rows: Sequence[dict[str, Any]], baseline: str = "mpc", candidate: str = "mpc-cbf") -> dict[str, Any]:
    """Summary of sweep rows: ``candidate`` vs ``baseline`` where both ran, every controller vs ``baseline``.

    Keys: ``mean_mae_reduction_pct``, ``mean_effort_increase_pct``,
    ``fraction_cbf_better`` (``None`` when no pair exists), ``pairs``,
    ``better`` and ``sign_test_p`` (lower MAE in k of the n independent pairs),
    ``mae_reduction`` and ``effort_increase`` (:func:`spread` over the pairs),
    ``seed_spread`` (:func:`seed_spread`: every figure per seed, its spread),
    ``trend`` (:func:`scale_trend`), ``versus_baseline`` {controller:
    :func:`pair_stats`}, ``controllers`` {controller: runs, failed, mean MAE,
    mean effort, relaxed steps and their fraction of all steps}.
    """
    main = pair_stats(rows, baseline, candidate)
    names = list(dict.fromkeys(r["controller"] for r in rows))
    per_controller = {}
    for name in names:
        mine = [r for r in rows if r["controller"] == name]
        good = [r for r in mine if _ok(r)]
        steps = sum(int(r.get("steps", 0)) for r in mine)
        relaxed = sum(int(r.get("relaxed_steps", 0)) for r in mine)
        per_controller[name] = {
            "runs": len(mine), "failed": len(mine) - len(good),
            "mean_mae_m": float(np.mean([r["mae_m"] for r in good])) if good else None,
            "mean_effort_n": float(np.mean([r["effort_n"] for r in good])) if good else None,
            "relaxed_steps": relaxed, "relaxed_fraction": relaxed / steps if steps else 0.0}
    return {"baseline": baseline, "candidate": candidate, "pairs": main["pairs"],
            "mean_mae_reduction_pct": main["mean_mae_reduction_pct"],
            "mean_effort_increase_pct": main["mean_effort_increase_pct"],
            "fraction_cbf_better": main["fraction_better"], "better": main["better"],
            "sign_test_p": main["sign_test_p"], "mae_reduction": main["mae_reduction"],
            "effort_increase": main["effort_increase"],
            "seed_spread": seed_spread(rows, baseline, candidate),
            "trend": scale_trend(rows, baseline, candidate),
            "versus_baseline": {n: {**pair_stats(rows, baseline, n), "seed_spread": seed_spread(rows, baseline, n)}
                                for n in names if n != baseline},
            "controllers": per_controller}


def _signed(value: float) -> str:
    """``value`` to one decimal with its sign; what rounds to zero is "+0.0" (a tie never reads "-0.0")."""
    return f"{round(value, 1) + 0.0:+.1f}"


def _pct(value: float | None) -> str:
    return "—" if value is None else f"{_signed(value)} %"


def format_summary(result: dict[str, Any]) -> str:
    """A sweep result (what :func:`fieldkit.study.sweep.run_sweep` returns) as a few lines of text."""
    s = result["summary"]
    scales = result["scales"]
    lines = [f"sweep of {result['scenario']}: {len(scales)} scale(s) {min(scales):g}–{max(scales):g} × "
             f"{len(result['seeds'])} seed(s) × {len(result['controllers'])} controller(s), "
             f"{result['duration_s']:g} s runs ({result['tasks']} tasks, {result['resumed']} already done)",
             f"{'controller':18s} {'runs':>5s} {'failed':>6s} {'mean MAE m':>11s} {'mean effort N':>14s} "
             f"{'relaxed':>8s}"]
    from fieldkit.safe_text import escape

    for name, c in s["controllers"].items():
        name = escape(name)  # names come from task files: never raw to a terminal
        mae = "—" if c["mean_mae_m"] is None else f"{c['mean_mae_m']:.4f}"
        effort = "—" if c["mean_effort_n"] is None else f"{c['mean_effort_n']:.2f}"
        lines.append(f"{name:18s} {c['runs']:5d} {c['failed']:6d} {mae:>11s} {effort:>14s} "
                     f"{c['relaxed_steps']:8d}")
    for name, v in s["versus_baseline"].items():
        if not v["pairs"]:
            continue
        reduction = v["mean_mae_reduction_pct"]
        ci = v["mae_reduction"]["ci95"]
        line = (f"{escape(name)} vs {escape(s['baseline'])} over {v['pairs']} independent (scale, seed) pair(s): "
                f"MAE {_pct(-reduction)}" + (f" (95 % interval {_signed(-ci[1])} … {_signed(-ci[0])} %)" if ci else "")
                + f", lower in {v['better']} of {v['pairs']}"
                + (f" (sign test p = {v['sign_test_p']:.2g})" if v["sign_test_p"] is not None else "")
                + f"; effort {_pct(v['mean_effort_increase_pct'])}")
        if name == s["candidate"] and s["trend"]["spearman_rho"] is not None:
            t = s["trend"]
            line += (f"; reduction vs scale: Spearman rho {t['spearman_rho']:+.2f} (p = {t['spearman_p']:.2g}), "
                     f"slope {t['slope_pct_per_scale']:+.1f} % per unit scale"
                     + (" — grows with the scale" if t["grows_with_scale"] else "")
                     + f"; reduction {t['at_smallest_scale_pct']:.1f} % at the smallest scale, "
                       f"{t['at_largest_scale_pct']:.1f} % at the largest, at most {t['largest_pct']:.1f} % "
                       f"(scale {t['scale_of_largest']:.3g})")
        lines.append(line)
    sp = s.get("seed_spread") or {}
    red, inc = sp.get("mean_mae_reduction_pct") or {}, sp.get("mean_effort_increase_pct") or {}
    if sp.get("seeds", 0) >= 2 and red.get("n") and inc.get("n"):
        lines.append(f"{s['candidate']} vs {s['baseline']}, each seed's sweep alone ({sp['seeds']} seeds): MAE "
                     f"change {-red['max']:+.1f} … {-red['min']:+.1f} %, effort change {inc['min']:+.1f} … "
                     f"{inc['max']:+.1f} %")
    return "\n".join(lines)
