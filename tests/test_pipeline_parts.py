"""The replay pipeline's water (`fieldkit.replay.pipeline`) on a 4 s PD-baseline run (fast: no NMPC solve).

The water a run meets is a table source built from :func:`_water`'s tables; :func:`_run_water` must hand the
same forces, currents and nominal τ̂ to the loop for every choice of water and current, and the true water of
a simulated trial must be the seeded process for one run and for a batch alike.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from fieldkit.control import make_controller
from fieldkit.model.paramfile import ParameterFile
from fieldkit.model.params import VesselParams
from fieldkit.recording.recording import Recording
from fieldkit.replay import pipeline as pl
from fieldkit.replay.counterfactual import replay_closed_loop
from fieldkit.replay.ensemble import Member
from fieldkit.replay.reconstruct import logged_table, reconstruct_disturbance
from fieldkit.sim import get_scenario, simulate

SCENARIO = replace(get_scenario("paper"), duration_s=4.0)


@pytest.fixture(scope="module")
def run() -> Recording:
    return simulate(make_controller("baseline"), SCENARIO, seed=1)


def _steps(source: object, ks: tuple[int, ...] = (0, 57, 123, 399)) -> np.ndarray:
    """Per plant step in ``ks`` (heading 0.3 rad): the body current velocity (u, v, r: 3 × runs values), then the
    body force (X, Y, N: 3 × runs)."""
    out = []
    for k in ks:
        cur, force = source.step(k, 0.01, 0.3, 0.0, 0.0)
        out.append(np.concatenate([np.ravel(np.asarray(x, float)) for x in (*cur, *force)]))
    return np.array(out)


def test_the_run_water_is_the_water_table_on_the_log_clock_for_every_choice(run):
    tab = logged_table(run)
    p2 = VesselParams(m11=14.0)
    taus = [reconstruct_disturbance(run, table=tab), reconstruct_disturbance(run, p2, table=tab)]
    members = [Member(VesselParams(), (1.0, 1.0, 1.0, 1.0), {}), Member(p2, (1.0, 1.0, 1.0, 1.0), {"m11": 14.0})]
    # (water, current) -> (a current velocity acts, a force acts)
    expected = {("reconstructed", "estimated"): (True, True), ("reconstructed", "lumped"): (False, True),
                ("zero", "estimated"): (False, False)}
    for (water, current), acts in expected.items():
        source, tau = pl._run_water(water, taus, members, run, tab, 2, current, 0.01, 400)
        forces, currents, expected_tau = pl._water(water, taus, members, run, tab, 2, current)
        steps = _steps(source)
        np.testing.assert_array_equal(steps, _steps(pl._table_source(tab, forces, currents, 0.01, 400)))
        pd.testing.assert_frame_equal(tau, expected_tau)
        assert (np.abs(steps[:, :8]).max() > 1e-3, np.abs(steps[:, 12:]).max() > 1e-3) == acts, (water, current)
        assert ("uc" in tau.columns) == (current == "estimated")  # the current split from τ̂ is reported beside it

def test_the_true_water_drives_a_batch_of_runs_as_it_drives_one(run):
    pfile = ParameterFile(VesselParams(), cov_names=("m11",), cov=np.diag([1e-12]))  # members: the nominal boat
    water = pl.TrueWater(SCENARIO, 1)
    one = replay_closed_loop(run, ("baseline",), logged_controller="baseline", disturbance=water)
    batch = replay_closed_loop(run, ("baseline",), logged_controller="baseline", disturbance=water, parameters=pfile,
                               ensemble=2)
    # three runs (the nominal and two members with the nominal's parameters) in the log's own water: each closes
    assert one.info["closure_error_vs_log_m"] < 1e-4
    assert batch.closure_error_m == pytest.approx(one.closure_error_m, rel=1e-6)
    assert list(batch.ensemble["closure_error_m"]) == pytest.approx([one.closure_error_m] * 2, rel=1e-3)
    pair = replay_closed_loop(run, ("baseline",), logged_controller="baseline", disturbance=water, parameters=pfile,
                              ensemble=1)  # two runs: the nominal and one member
    assert list(pair.ensemble["closure_error_m"]) == pytest.approx([one.closure_error_m], rel=1e-3)


def test_the_replay_reports_the_yaw_bound_it_met_and_a_log_without_a_clock_starts_at_0_ns(run):
    meta = {k: v for k, v in run.meta.items() if k != "t0_ns"}
    res = replay_closed_loop(Recording(dict(run.tables), meta), ("baseline",), logged_controller="baseline")
    assert res.runs["closure"].meta["t0_ns"] == 0
    m33 = VesselParams().m33
    assert res.info["observed_w_bar_yaw"] == pytest.approx(res.disturbance["N"].abs().max() / m33, rel=1e-12)
    assert res.info["w_bar_yaw"] == res.info["observed_w_bar_yaw"] > 0  # no CBF among the runs: the observed bound
    # the PD baseline has no NMPC or CBF settings to report; no CBF asks for a fitted path: the logged reference
    assert res.info["controller_settings"] == {"baseline": {"sources": {}}}
    assert res.info["barrier_reference"] == "logged"
    # the current split from τ̂ (the default): its mean is reported, from the nominal τ̂ the result carries
    est = res.info["current_estimate"]
    assert est["mean_mps"] == pytest.approx([res.disturbance["uc"].mean(), res.disturbance["vc"].mean()], rel=1e-12)
    assert est["time_constant_s"] == res.disturbance.attrs["current_time_constant_s"] > 0
    zero = replay_closed_loop(Recording(dict(run.tables), {**meta, "t0_ns": 0}), ("baseline",),
                              logged_controller="baseline")
    assert zero.runs["closure"].meta["t0_ns"] == 0


def test_each_member_is_reconstructed_with_its_own_model_and_gains_in_the_nominal_window(run):
    tab = logged_table(run)
    nominal = ParameterFile(VesselParams(m11=13.0), thrust_gains=(0.9, 0.9, 1.0, 1.0))
    member = Member(VesselParams(m11=15.0), (0.6, 0.6, 1.0, 1.0), {"m11": 15.0})
    taus = pl._reconstructions(run, nominal, [Member(nominal.params, nominal.thrust_gains, {}), member], None, tab)
    expected0 = reconstruct_disturbance(run, VesselParams(m11=13.0), (0.9, 0.9, 1.0, 1.0))
    pd.testing.assert_frame_equal(taus[0], expected0)
    window = expected0.attrs["window_s"]
    expected1 = reconstruct_disturbance(run, VesselParams(m11=15.0), (0.6, 0.6, 1.0, 1.0), window_s=window)
    pd.testing.assert_frame_equal(taus[1], expected1)
    assert taus[1].attrs["window_s"] == window
    # a heavier boat with weaker surge thrusters: more of the surge force is the water's
    assert not np.allclose(taus[1]["X"], taus[0]["X"])


def test_an_unknown_logged_controller_is_refused_with_the_names_to_choose_from(run):
    from fieldkit.errors import ConfigError

    with pytest.raises(ConfigError) as err:
        pl._checked_names(run, ("baseline",), "autopilot", "estimated", "reconstructed")
    assert str(err.value) == ("the logged controller 'autopilot' is not one fieldkit can replay; name the registered "
                              "controller closest to it as the logged controller (baseline, mpc, mpc-stiff, mpc-cbf, "
                              "mpc-cbf-weighted)")


def _track(offsets: np.ndarray, status: list[str] | None = None) -> Recording:
    """Reference x = t, y = 0 on 40 samples at 0.1 s; the state ``offsets`` to the side; thrust 1 N each."""
    t = np.round(np.arange(40) * 0.1, 9)
    ref = pd.DataFrame({"x": t, "y": 0.0, "psi": 0.0, "u": 1.0, "v": 0.0, "r": 0.0}, index=t)
    state = ref.copy()
    state["y"] = offsets
    tables = {"state": state, "reference": ref, "thrust": pd.DataFrame(1.0, index=t, columns=["f1", "f2", "f3", "f4"])}
    if status is not None:
        tables["controller"] = pd.DataFrame({"solve_ms": 1.0, "status": status}, index=t)
    return Recording(tables, {"source": "test"})


def test_the_ensemble_table_measures_each_member_from_t_start_and_one_failed_solve_flags_a_run():
    late = np.where(np.arange(40) < 20, 0.1, 0.3)  # 0.1 m off before t = 2 s, 0.3 m after
    logged = _track(late)
    tau = pd.DataFrame({"X": np.zeros(40), "Y": np.zeros(40), "N": np.zeros(40)}, index=logged.table("state").index)
    members = [Member(VesselParams(), (1.0, 1.0, 1.0, 1.0), {}), Member(VesselParams(m11=13.0), (1.0,) * 4,
                                                                        {"m11": 13.0})]
    res = pl._summarise(logged, logged.table("state"), [{"baseline": _track(late)}, {"baseline": _track(late)}],
                        members, ("baseline",), "baseline", tau, ParameterFile(VesselParams()), 1, 7, 2.0, None,
                        {"window_s": 0.5})
    assert list(res.ensemble["mae_m"]) == pytest.approx([0.3])  # over t ≥ 2 s only (0.2 m over the whole run)
    once = pl.run_metrics(_track(np.full(40, 0.1), status=["ok"] * 39 + ["fallback"]), 0.0)
    assert (once["failed_solves"], once["solver_failed"]) == (1, True)


def test_the_result_names_its_parameter_file_and_measures_its_reconstruction_against_the_truth(run):
    named = ParameterFile(VesselParams(), path="/trials/boat.toml")
    res = replay_closed_loop(run, ("baseline",), logged_controller="baseline", parameters=named)
    assert res.params == "/trials/boat.toml"
    # a simulated log knows the water it met: the reconstruction's RMS error against it is reported
    from fieldkit.replay.reconstruct import disturbance_rms_error

    assert res.disturbance_rms_error == disturbance_rms_error(res.disturbance) is not None
    assert {"X_n", "Y_n", "N_nm", "force_rel"} <= set(res.disturbance_rms_error)
