"""Comparisons between controllers and the controller's own record (solve times, relaxed steps)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from fieldkit.recording.recording import Recording

__all__ = ["pct_change", "compare_runs", "controller_summary", "RELAXED_FLAG_FRACTION"]

#: Fraction of relaxed (non-CBF) steps above which a run is flagged.
RELAXED_FLAG_FRACTION = 0.01


def pct_change(value: float, baseline: float) -> float:
    """100 (value − baseline) / baseline [%]; NaN when the baseline is zero or not finite."""
    if not (math.isfinite(baseline) and math.isfinite(value)) or baseline == 0:
        return math.nan
    return 100.0 * (value - baseline) / baseline


def compare_runs(metrics: Mapping[str, Any], baseline: str,
                 keys: tuple[str, ...] = ("mae_m", "effort_n", "rmse_m", "max_error_m")) -> dict[str, dict[str, float]]:
    """Percentage change of every run's figures against the run named ``baseline``.

    ``metrics`` maps run names to :class:`~fieldkit.metrics.RunMetrics` (or
    dicts with the same keys). Returns ``{name: {"mae_m_pct": ..., ...}}`` for
    every run except the baseline. The runs must share a window: comparing
    efforts over different N is meaningless, so a mismatch raises ValueError.
    """
    def get(m: Any, k: str) -> Any:
        return m[k] if isinstance(m, Mapping) else getattr(m, k)

    base = metrics[baseline]
    out = {}
    for name, m in metrics.items():
        if name == baseline:
            continue
        for k in ("samples", "t_start_s"):
            try:
                same = get(m, k) == get(base, k)
            except (KeyError, AttributeError):
                continue
            if not same:
                raise ValueError(f"runs {name!r} and {baseline!r} have different windows ({k})")
        out[name] = {f"{k}_pct": pct_change(float(get(m, k)), float(get(base, k))) for k in keys}
    return out


def controller_summary(rec: Recording) -> dict[str, Any]:
    """Solve-time statistics, failed solves and relaxed steps from the controller table.

    Relaxed steps (the CBF filter's QP was infeasible and a slack was used:
    not a CBF step) are counted from the table's boolean ``relaxed`` column,
    which the closed loop records when the controller's step info carries one,
    or else from a ``status`` that says ``relaxed``. Runs whose controller
    reports neither get no relaxed fields.
    """
    table = rec.table("controller")
    ms = table["solve_ms"].to_numpy(dtype=float) if "solve_ms" in table else np.zeros(0)
    ms = ms[np.isfinite(ms)]
    status = table["status"].astype(str) if "status" in table else None
    out: dict[str, Any] = {"solve_ms": {"median": float(np.median(ms)) if ms.size else None,
                                        "p95": float(np.percentile(ms, 95)) if ms.size else None},
                           "failed_solves": int(status.str.contains("fallback").sum()) if status is not None else 0}
    relaxed = None
    if "relaxed" in table:
        relaxed = table["relaxed"].fillna(False).astype(bool).to_numpy()
    elif status is not None and status.str.contains("relaxed").any():
        relaxed = status.str.contains("relaxed").to_numpy()
    if relaxed is not None:
        fraction = float(relaxed.mean()) if relaxed.size else 0.0
        out.update({"relaxed_steps": int(relaxed.sum()), "relaxed_fraction": fraction,
                    "relaxed_flag": fraction > RELAXED_FLAG_FRACTION})
    return out
