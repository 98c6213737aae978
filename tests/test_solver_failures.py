"""Solver failures in a replay are counted per run and flagged, never silently compared (issue 12 item 6)."""

from __future__ import annotations

import pandas as pd

from fieldkit.control.baseline import BaselineController
from fieldkit.replay.counterfactual import failed_solves, run_metrics
from fieldkit.replay.result import ReplayResult
from fieldkit.sim import get_scenario, simulate


def _with_statuses(rec, statuses, qp=None):
    table = rec.table("controller").iloc[: len(statuses)].copy()
    table["status"] = statuses
    if qp is not None:
        table["qp_status"] = qp
    return rec.with_tables(controller=table)


def test_failed_solves_counted_by_hand():
    rec = simulate(BaselineController(), get_scenario("calm"), duration_s=1.0, seed=1)
    statuses = ["ok", "fallback: max_iter", "relaxed", "relaxed; fallback: infeasible", "ok", "ok"]
    qp = ["solved", "solved", "relaxed", "solved", "OSQP status primal infeasible", "solved"]
    bad = _with_statuses(rec, statuses, qp)
    assert failed_solves(bad) == 3  # two NMPC fallbacks, one QP OSQP did not solve; "relaxed" is not a failure
    m = run_metrics(bad, 0.0)
    assert m["failed_solves"] == 3 and m["solver_failed"] is True
    clean = run_metrics(rec, 0.0)
    assert clean["failed_solves"] == 0 and clean["solver_failed"] is False
    assert m["mae_m"] == clean["mae_m"]  # the metric itself is untouched: the flag says not to trust it


def test_summary_marks_runs_with_failed_solves():
    metrics = {"closure": {"mae_m": 0.1, "effort_n": 10.0, "failed_solves": 0},
               "mpc": {"mae_m": 0.2, "effort_n": 12.0, "failed_solves": 4}}
    res = ReplayResult(mode="closed-loop", source="bag", logged_controller="mpc", controllers=("mpc",),
                       runs={}, metrics=metrics, differences={}, closure_error_m=0.0, disturbance=pd.DataFrame(),
                       disturbance_rms_error=None, ensemble=None, params=None, t_start_s=0.0, info={})
    lines = res.summary_lines()
    assert "4 FAILED SOLVE(S)" in next(line for line in lines if line.strip().startswith("mpc "))
    assert "FAILED" not in next(line for line in lines if line.strip().startswith("closure"))
