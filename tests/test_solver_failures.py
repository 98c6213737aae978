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


def test_ensemble_member_with_failed_solves_is_left_out_of_the_bands():
    """Four members; the one whose counterfactual fell back is listed but not in the median or band."""
    import numpy as np

    from fieldkit.metrics import tracking_metrics
    from fieldkit.model.paramfile import ParameterFile
    from fieldkit.model.params import VesselParams
    from fieldkit.replay.ensemble import Member
    from fieldkit.replay.pipeline import _summarise
    from fieldkit.replay.reconstruct import logged_table

    runs = [simulate(BaselineController(), get_scenario("paper"), duration_s=4.0, seed=s) for s in range(5)]
    rec = runs[0]
    failing = _with_statuses(runs[3], ["fallback: nan"] * len(runs[3].table("controller")))
    per_member = [{"baseline": rec, "mpc": runs[1]}, {"baseline": rec, "mpc": runs[1]},
                  {"baseline": rec, "mpc": runs[2]}, {"baseline": rec, "mpc": failing},
                  {"baseline": rec, "mpc": runs[4]}]
    members = [Member(VesselParams(), (1.0, 1.0, 1.0, 1.0), {"m11": float(k)}) for k in range(5)]
    tau = pd.DataFrame({"X": [0.0], "Y": [0.0], "N": [0.0]})
    res = _summarise(rec, logged_table(rec), per_member, members, ("mpc",), "baseline", tau,
                     ParameterFile(VesselParams()), 4, 0, 0.0, "bag", {})
    mae = {k: tracking_metrics(runs[k]).mae_m for k in (1, 2, 3, 4)}
    assert len(set(mae.values())) == 4  # the seeds give distinct runs, so the exclusion is visible
    assert res.metrics["mpc"]["median"]["mae_m"] == np.median([mae[1], mae[2], mae[4]])  # member of run 3 out
    assert res.info["ensemble_members_with_failed_solves"] == 1
    assert len(res.ensemble) == 8 and int(res.ensemble["failed_solves"].gt(0).sum()) == 1  # still listed
