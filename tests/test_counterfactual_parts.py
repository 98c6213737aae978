"""The counterfactual replay's parts, each against a hand-computed answer (fast: no NMPC solve).

The summary (``_summarise``) is fed recordings built here whose MAE, effort and
closure error are known in closed form: a straight reference ``x = t, y = 0``
and a state displaced sideways by a chosen offset (MAE = the offset; the
smoother of the closure error keeps a straight line), four thrusters at a
constant ``f`` (effort = √(n (4 f)²)). The end-to-end replays use the PD
baseline, whose step is a few arithmetic operations, on a 6 s simulated run.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from fieldkit.control import make_controller
from fieldkit.errors import ConfigError
from fieldkit.model.paramfile import ParameterFile
from fieldkit.model.params import VesselParams
from fieldkit.recording.recording import Recording
from fieldkit.replay import counterfactual as cf
from fieldkit.replay import pipeline as pl
from fieldkit.replay.deployed import ObservedBound, deployed_controllers
from fieldkit.replay.ensemble import Member
from fieldkit.replay.reconstruct import logged_table, reconstruct_disturbance
from fieldkit.sim import get_scenario, simulate
from fieldkit.sim.loop import GeneratedDisturbance, TableDisturbance

N, DT = 40, 0.1
T = np.round(np.arange(N) * DT, 9)


def _track(offset: float | np.ndarray, f: float, status: list[str] | None = None,
           relaxed: list[bool] | None = None, meta: dict[str, object] | None = None) -> Recording:
    """Reference x = t, y = 0; state displaced by ``offset`` in y; all four thrusters at ``f``."""
    zeros = np.zeros(N)
    ref = pd.DataFrame({"x": T, "y": zeros, "psi": zeros, "u": np.ones(N), "v": zeros, "r": zeros}, index=T)
    state = ref.copy()
    state["y"] = np.broadcast_to(offset, (N,)).astype(float)
    thrust = pd.DataFrame({c: np.full(N, f) for c in ("f1", "f2", "f3", "f4")}, index=T)
    tables = {"state": state, "reference": ref, "thrust": thrust}
    if status is not None or relaxed is not None:
        ctrl = pd.DataFrame({"solve_ms": np.ones(N)}, index=T)
        if status is not None:
            ctrl["status"] = status
        if relaxed is not None:
            ctrl["relaxed"] = relaxed
        tables["controller"] = ctrl
    return Recording(tables, meta or {"source": "test"})


def _effort(f: float, n: int = N) -> float:
    return math.sqrt(n * (4 * f) ** 2)


def _summarise(logged: Recording, per_member: list[dict[str, Recording]], names: tuple[str, ...],
               logged_name: str = "mpc", members: list[Member] | None = None, ensemble: int | None = None,
               t_start_s: float = 0.0, source: str | None = None) -> object:
    tab = logged.table("state")
    tau = pd.DataFrame({"X": np.zeros(N), "Y": np.zeros(N), "N": np.zeros(N)}, index=T)
    members = members or [Member(VesselParams(), (1.0, 1.0, 1.0, 1.0), {})]
    return pl._summarise(logged, tab, per_member, members, names, logged_name, tau, ParameterFile(VesselParams()),
                         ensemble, 7, t_start_s, source, {"window_s": 0.5})


def test_differences_are_changes_against_the_closure_run_and_against_the_log():
    logged = _track(0.10, 1.0)
    runs = {"mpc": _track(0.12, 1.5), "baseline": _track(0.06, 3.0)}
    res = _summarise(logged, [runs], ("mpc", "baseline"))
    assert set(res.differences) == {"baseline"}  # the logged controller is the closure run, not a difference
    d = res.differences["baseline"]
    assert d["mae_pct"] == pytest.approx(100 * (0.06 - 0.12) / 0.12)          # -50 %
    assert d["effort_pct"] == pytest.approx(100 * (3.0 - 1.5) / 1.5)          # +100 %
    assert d["mae_pct_vs_logged"] == pytest.approx(100 * (0.06 - 0.10) / 0.10)  # -40 %
    assert d["effort_pct_vs_logged"] == pytest.approx(100 * (3.0 - 1.0) / 1.0)  # +200 %
    assert d["band95"] is None and "median" not in d
    assert res.metrics["logged"]["mae_m"] == pytest.approx(0.10)
    assert res.metrics["closure"]["mae_m"] == pytest.approx(0.12)
    assert res.metrics["closure"]["effort_n"] == pytest.approx(_effort(1.5))
    assert res.metrics["baseline"]["mae_m"] == pytest.approx(0.06)
    assert set(res.metrics) == {"logged", "closure", "mpc", "baseline"}
    assert "t_start_s" not in res.metrics["logged"] and res.metrics["logged"]["samples"] == N
    # the closure run is 2 cm beside the logged track all along
    assert res.closure_error_m == pytest.approx(0.02)
    assert res.info["closure_error_m"] == pytest.approx(0.02)
    assert res.info["closure_error_vs_log_m"] == pytest.approx(0.02)
    assert res.info["noise_floor_m"] == pytest.approx(0.0, abs=1e-12)
    assert res.info["solver_failures"] == {} and res.ensemble is None
    assert res.runs["logged"] is logged and res.runs["closure"] is runs["mpc"] and res.runs["baseline"] is runs["baseline"]
    assert (res.mode, res.logged_controller, res.controllers, res.t_start_s) == ("closed-loop", "mpc",
                                                                                ("mpc", "baseline"), 0.0)
    assert res.info["window_s"] == 0.5 and res.params is None


def test_a_zero_reference_effort_gives_no_percentage():
    res = _summarise(_track(0.1, 1.0), [{"mpc": _track(0.1, 0.0), "baseline": _track(0.2, 1.0)}], ("baseline",))
    d = res.differences["baseline"]
    assert math.isnan(d["effort_pct"])
    assert d["mae_pct"] == pytest.approx(100.0)
    assert d["effort_pct_vs_logged"] == pytest.approx(0.0)


def test_the_metrics_and_the_closure_error_start_at_t_start():
    late = T >= 2.0
    logged = _track(0.10, 1.0)
    closure = _track(np.where(late, 0.11, 0.30), 1.0)  # 20 cm off before t = 2 s, 1 cm after
    cand = _track(np.where(late, 0.05, 0.50), 2.0)
    res = _summarise(logged, [{"mpc": closure, "baseline": cand}], ("baseline",), t_start_s=2.0)
    assert res.closure_error_m == pytest.approx(0.01)
    assert res.metrics["closure"]["mae_m"] == pytest.approx(0.11)
    assert res.metrics["baseline"]["samples"] == int(late.sum())
    assert res.metrics["baseline"]["effort_n"] == pytest.approx(_effort(2.0, int(late.sum())))
    assert res.differences["baseline"]["mae_pct"] == pytest.approx(100 * (0.05 - 0.11) / 0.11)
    assert res.t_start_s == 2.0
    full = _summarise(logged, [{"mpc": closure, "baseline": cand}], ("baseline",))
    assert full.closure_error_m == pytest.approx((20 * 0.20 + 20 * 0.01) / 40)


def test_failed_solves_and_relaxed_steps_are_counted_per_run():
    status = ["ok"] * (N - 3) + ["fallback"] * 3
    relaxed = [False] * (N - 5) + [True] * 5
    run = _track(0.1, 1.0, status=status, relaxed=relaxed)
    m = cf.run_metrics(run, 0.0)
    assert (m["failed_solves"], m["solver_failed"], m["relaxed_steps"]) == (3, True, 5)
    assert "t_start_s" not in m and m["mae_m"] == pytest.approx(0.1)
    late = cf.run_metrics(run, T[N - 2])  # the failed-solve count is of the whole run, the metrics of the window
    assert late["samples"] == 2 and late["failed_solves"] == 3
    clean = cf.run_metrics(_track(0.1, 1.0, status=["ok"] * N), 0.0)
    assert (clean["failed_solves"], clean["solver_failed"]) == (0, False) and "relaxed_steps" not in clean
    res = _summarise(_track(0.1, 1.0), [{"mpc": _track(0.1, 1.0), "baseline": run}], ("baseline",))
    assert res.info["solver_failures"] == {"baseline": 3}


def _member(m11: float) -> Member:
    return Member(VesselParams(m11=m11), (1.0, 1.0, 1.0, 1.0), {"m11": m11})


def test_the_ensemble_bands_are_paired_per_member_and_leave_out_failed_members():
    logged = _track(0.10, 1.0)
    fail = ["ok"] * (N - 1) + ["fallback"]
    members = [_member(12.0), _member(11.0), _member(13.0), _member(14.0)]
    per_member = [{"mpc": _track(0.10, 1.0), "baseline": _track(0.05, 2.0)},  # nominal
                  {"mpc": _track(0.10, 1.0), "baseline": _track(0.08, 1.5)},  # member 0: -20 %, +50 %
                  {"mpc": _track(0.20, 2.0), "baseline": _track(0.10, 2.0)},  # member 1: -50 %, 0 %
                  {"mpc": _track(0.10, 1.0), "baseline": _track(0.30, 1.0, status=fail)}]  # member 2: failed
    res = _summarise(logged, per_member, ("baseline",), members=members, ensemble=3)
    table = res.ensemble
    assert list(table["member"]) == [0, 0, 1, 1, 2, 2]
    assert list(table["controller"]) == ["mpc", "baseline"] * 3
    assert list(table["m11"]) == [11.0, 11.0, 13.0, 13.0, 14.0, 14.0]
    assert list(table["failed_solves"]) == [0, 0, 0, 0, 0, 1]
    assert table["mae_m"].to_numpy() == pytest.approx([0.10, 0.08, 0.20, 0.10, 0.10, 0.30])
    assert table["closure_error_m"].to_numpy() == pytest.approx([0.0, 0.0, 0.10, 0.10, 0.0, 0.0], abs=1e-12)
    assert res.info["ensemble_members_with_failed_solves"] == 1
    assert res.info["ensemble_seed"] == 7
    # medians and bands over members 0 and 1 only; the band of two values is at 2.5 % and 97.5 % between them
    d = res.differences["baseline"]
    assert d["median"]["mae_pct"] == pytest.approx(-35.0)
    assert d["median"]["effort_pct"] == pytest.approx(25.0)
    assert d["band95"]["mae_pct"] == pytest.approx([-50 + 0.025 * 30, -50 + 0.975 * 30])
    assert d["band95"]["effort_pct"] == pytest.approx([0.025 * 50, 0.975 * 50])
    assert d["mae_pct"] == pytest.approx(-50.0)  # the nominal member's own difference stays
    closure = res.metrics["closure"]
    assert closure["median"]["mae_m"] == pytest.approx(0.15)
    assert closure["band95"]["effort_n"] == pytest.approx([_effort(1.0 + 0.025), _effort(1.0 + 0.975)])
    assert res.metrics["baseline"]["median"]["mae_m"] == pytest.approx(0.09)
    assert res.metrics["baseline"]["median"]["effort_n"] == pytest.approx(_effort(1.75))
    assert res.info["closure_error_median_m"] == pytest.approx(0.05)
    assert res.info["closure_error_band95_m"] == pytest.approx([0.0025, 0.0975])
    assert res.metrics["closure"]["mae_m"] == pytest.approx(0.10)  # the nominal's metric is kept beside the band


def test_controller_and_water_choices_are_checked_with_a_message():
    rec = _track(0.1, 1.0, meta={"controller": "baseline"})
    with pytest.raises(ConfigError, match="unknown controller|not a registered|controller"):
        pl._checked_names(rec, ("warp-drive",), None, "estimated", "reconstructed")
    with pytest.raises(ConfigError, match="'autopilot' is not one fieldkit can replay.*baseline, mpc"):
        pl._checked_names(rec, ("mpc",), "autopilot", "estimated", "reconstructed")
    with pytest.raises(ConfigError, match="current must be 'estimated' or 'lumped', got 'tidal'"):
        pl._checked_names(rec, ("mpc",), "baseline", "tidal", "reconstructed")
    with pytest.raises(ConfigError, match="disturbance must be .* got 'calm'"):
        pl._checked_names(rec, ("mpc",), "baseline", "lumped", "calm")
    with pytest.raises(ConfigError, match="got 3"):
        pl._checked_names(rec, ("mpc",), "baseline", "lumped", 3)
    for water in ("reconstructed", "zero", pd.DataFrame({"X": [0.0]}), cf.TrueWater(None, 1)):
        for current in ("estimated", "lumped"):
            assert pl._checked_names(rec, ("mpc", "baseline"), None, current, water) == (("mpc", "baseline"),
                                                                                          "baseline")


def test_the_water_and_the_source_are_named():
    assert pl._water_name(cf.TrueWater(None, 12)) == "true process (seed 12)"
    assert pl._water_name(pd.DataFrame({"X": [1.0]})) == "given force table"
    assert pl._water_name("zero") == "zero"
    assert pl.source_name(Recording({}, {"paths": ["/data/trial.mcap", "/data/b.mcap"]})) == "/data/trial.mcap"
    assert pl.source_name(Recording({}, {"paths": [], "source": "sim"})) == "sim"
    assert pl.source_name(Recording({}, {})) == "recording"


def test_the_current_summary_measures_its_error_after_the_first_20_s():
    t = np.arange(31.0)
    early = t < 20.0
    vc = np.where(early, 0.0, 0.5)
    vc[20] = 0.9  # at t = 20 s, the first sample kept: an error of 0.8 m/s; after it 0.4 m/s
    tau = pd.DataFrame({"uc": np.where(early, 1.0, 0.3), "vc": vc,
                        "uc_true": np.full(31, 0.3), "vc_true": np.full(31, 0.1)}, index=t)
    tau.attrs["current_time_constant_s"] = 20.0
    s = pl._current_summary(tau)
    assert s["mean_mps"] == pytest.approx([(20 * 1.0 + 11 * 0.3) / 31, (0.9 + 10 * 0.5) / 31])
    assert s["time_constant_s"] == 20.0
    rms = math.sqrt((0.8**2 + 10 * 0.4**2) / 11)  # only the 11 samples from t = 20 s
    assert s["rms_error_mps"] == pytest.approx(rms)
    assert s["rms_error_rel"] == pytest.approx(rms / math.hypot(0.3, 0.1))
    short = pl._current_summary(tau.iloc[:15])  # no sample after 20 s: no error figure
    assert "rms_error_mps" not in short and "rms_error_rel" not in short
    without = pl._current_summary(pd.DataFrame({"uc": [0.1, 0.3], "vc": [0.0, 0.0]}, index=[0.0, 1.0]))
    assert without == {"mean_mps": pytest.approx([0.2, 0.0]), "time_constant_s": None}
    still = tau.assign(uc_true=0.0, vc_true=0.0)
    assert pl._current_summary(still)["rms_error_rel"] == pytest.approx(pl._current_summary(still)["rms_error_mps"]
                                                                        / 1e-12)


def test_the_cbf_bound_is_the_deployed_filters_else_the_observed_one():
    rec = _track(0.1, 1.0)
    observed = ObservedBound(0.5, 0.25)
    plain = deployed_controllers(("mpc", "baseline"), rec, None, None, "deployed", observed)
    assert pl._cbf_bound(plain.values(), observed) == {"w_bar": 0.5, "w_bar_yaw": 0.25}
    with_cbf = deployed_controllers(("mpc", "mpc-cbf"), rec, None, None, "observed", observed)
    assert pl._cbf_bound(with_cbf.values(), observed) == {"w_bar": 0.5, "w_bar_yaw": 0.25}
    deployed = deployed_controllers(("mpc", "mpc-cbf"), rec, None, None, "deployed", observed)
    cbf = deployed["mpc-cbf"].cbf
    assert pl._cbf_bound(deployed.values(), observed) == {"w_bar": cbf.w_bar, "w_bar_yaw": cbf.w_bar_yaw}
    assert (cbf.w_bar, cbf.w_bar_yaw) != (0.5, 0.25)


# --- end to end with the PD baseline (a 6 s run; each replay ~0.1 s) ------------------------------------------

SCENARIO = replace(get_scenario("paper"), duration_s=6.0)


@pytest.fixture(scope="module")
def run() -> Recording:
    return simulate(make_controller("baseline"), SCENARIO, seed=1)


def test_with_the_true_water_the_replay_of_the_baseline_closes_on_its_log(run):
    res = cf.replay_closed_loop(run, ("baseline",), logged_controller="baseline",
                                disturbance=cf.TrueWater(SCENARIO, 1), x0=SCENARIO.x0)
    other = cf.replay_closed_loop(run, ("baseline",), logged_controller="baseline",
                                  disturbance=cf.TrueWater(SCENARIO, 2), x0=SCENARIO.x0)
    # the very water of the log closes to a tenth of a millimetre; another seed's water is a centimetre off
    assert res.info["closure_error_vs_log_m"] < 1e-4
    assert other.info["closure_error_vs_log_m"] > 50 * res.info["closure_error_vs_log_m"]
    assert res.info["disturbance"] == "true process (seed 1)"
    assert res.runs["closure"].meta["disturbance"] == "true process (seed 1)"
    assert res.differences == {}


def test_still_water_leaves_the_replay_far_from_a_disturbed_log(run):
    rebuilt = cf.replay_closed_loop(run, ("baseline",), logged_controller="baseline")
    still = cf.replay_closed_loop(run, ("baseline",), logged_controller="baseline", disturbance="zero")
    zero_table = pd.DataFrame(0.0, index=run.table("state").index, columns=["X", "Y", "N"])
    given = cf.replay_closed_loop(run, ("baseline",), logged_controller="baseline", disturbance=zero_table)
    assert rebuilt.closure_error_m < 0.005
    assert still.closure_error_m > 10 * rebuilt.closure_error_m
    # a table of zero forces is still water too; the name says which was given
    assert np.allclose(given.runs["closure"].table("state").to_numpy(), still.runs["closure"].table("state").to_numpy())
    assert (still.info["disturbance"], given.info["disturbance"]) == ("zero", "given force table")
    # still water reports what was reconstructed all the same
    assert np.allclose(still.disturbance[["X", "Y", "N"]].to_numpy(), rebuilt.disturbance[["X", "Y", "N"]].to_numpy())


def test_a_given_inertial_force_table_is_interpolated_at_the_log_times(run):
    tab = logged_table(run)
    tau = reconstruct_disturbance(run, table=tab)
    members = [Member(VesselParams(), (1.0, 1.0, 1.0, 1.0), {})] * 2
    given = pd.DataFrame({"X": [0.0, 6.0], "Y": [1.0, 1.0], "N": [0.0, -3.0], "uc": [0.2, 0.2], "vc": [0.0, 0.6]},
                         index=[0.0, 6.0])
    forces, currents, nominal = pl._water(given, [tau, tau], members, run, tab, 3, "estimated")
    t = tab.index.to_numpy(float)
    assert forces.shape == (6, len(t), 3) and currents.shape == (6, len(t), 2)
    assert forces[4, :, 0] == pytest.approx(t)           # X = t
    assert forces[0, :, 2] == pytest.approx(-0.5 * t)    # N = -t / 2
    assert currents[5, :, 1] == pytest.approx(0.1 * t)   # vc = t / 10
    assert nominal is tau
    forces, currents, _ = pl._water(given[["X", "Y", "N"]], [tau, tau], members, run, tab, 1, "estimated")
    assert forces.shape == (2, len(t), 3) and currents is None


def test_the_reconstructed_water_per_member_and_the_current_split(run):
    tab = logged_table(run)
    p2 = VesselParams(m11=14.0)
    taus = [reconstruct_disturbance(run, table=tab), reconstruct_disturbance(run, p2, table=tab)]
    members = [Member(VesselParams(), (1.0, 1.0, 1.0, 1.0), {}), Member(p2, (1.0, 1.0, 1.0, 1.0), {"m11": 14.0})]
    lumped, none, tau0 = pl._water("reconstructed", taus, members, run, tab, 2, "lumped")
    assert none is None and tau0 is taus[0]
    assert lumped.shape == (4, len(tab), 3)
    assert np.array_equal(lumped[0], taus[0][["X", "Y", "N"]].to_numpy()) and np.array_equal(lumped[1], lumped[0])
    assert np.array_equal(lumped[3], taus[1][["X", "Y", "N"]].to_numpy())
    split, currents, tau_c = pl._water("reconstructed", taus, members, run, tab, 2, "estimated")
    assert currents.shape == (4, len(tab), 2)
    # the split moves the current's share of τ̂ into a velocity: the residual force is what is applied
    assert np.array_equal(split[0], tau_c[["X_res", "Y_res", "N_res"]].to_numpy())
    assert np.array_equal(currents[0], tau_c[["uc", "vc"]].to_numpy())
    assert np.array_equal(tau_c[["X", "Y", "N"]].to_numpy(), taus[0][["X", "Y", "N"]].to_numpy())
    # the simulated run knows its current: it is carried beside the estimate, at the log's times
    d = run.table("disturbance")
    assert tau_c["uc_true"].to_numpy() == pytest.approx(np.interp(tab.index, d.index, d["uc"]))
    assert tau_c["vc_true"].to_numpy() == pytest.approx(np.interp(tab.index, d.index, d["vc"]))
    assert tau_c.attrs["method"] == taus[0].attrs["method"] and "current_time_constant_s" in tau_c.attrs
    from fieldkit.replay.current import split_current

    sp = split_current(taus[0], tab, VesselParams())
    assert np.array_equal(tau_c[["uc_std", "vc_std"]].to_numpy(), sp[["uc_std", "vc_std"]].to_numpy())
    # a log without a known current (no disturbance table) gets the estimate and no truth
    bare = Recording({k: v for k, v in run.tables.items() if k != "disturbance"}, run.meta)
    _, _, tau_b = pl._water("reconstructed", taus, members, bare, tab, 1, "estimated")
    assert "uc" in tau_b.columns and "uc_true" not in tau_b.columns
    still, no_current, _ = pl._water("zero", taus, members, run, tab, 2, "estimated")
    assert still.shape == split.shape and not still.any() and no_current is None


def test_the_water_of_a_run_starts_at_its_first_sample(run):
    tab = logged_table(run)
    tau = reconstruct_disturbance(run, table=tab)
    members = [Member(VesselParams(), (1.0, 1.0, 1.0, 1.0), {})]
    shifted = tab.copy()
    shifted.index = shifted.index + 100.0
    source, tau0 = pl._run_water("reconstructed", [tau], members, run, shifted, 1, "lumped", 0.01, 600)
    assert isinstance(source, TableDisturbance) and tau0 is tau
    true = pl._run_water(cf.TrueWater(get_scenario("paper"), 4), [tau], members, run, tab, 2, "lumped", 0.01, 600)
    assert isinstance(true[0], GeneratedDisturbance) and true[1] is tau
    # the table starts at t = 0 whatever the log's clock: the same forces at the same step
    plain, _ = pl._run_water("reconstructed", [tau], members, run, tab, 1, "lumped", 0.01, 600)
    assert source.step(250, 0.01, 0.0, 0.0, 0.0) == plain.step(250, 0.01, 0.0, 0.0, 0.0)
    # at heading 0 the body frame is the inertial one: the force of the table's row at t0 + 2.5 s
    assert plain.step(250, 0.01, 0.0, 0.0, 0.0)[1] == pytest.approx(tuple(tau[["X", "Y", "N"]].to_numpy()[25]))


def test_the_replay_states_its_settings_and_names_its_runs(run):
    seen: list[float] = []
    meta = dict(run.meta, paths=["/trials/day1.mcap"], t0_ns=123)
    rec = Recording(dict(run.tables), meta)
    res = cf.replay_closed_loop(rec, ("baseline",), logged_controller="baseline", dt_control=0.2, dt_plant=0.02,
                                progress=seen.append, current="lumped")
    assert res.source == "/trials/day1.mcap"
    closure = res.runs["closure"]
    assert closure.meta["replayed"] == "/trials/day1.mcap" and closure.meta["controller"] == "baseline"
    assert closure.meta["member"] is None and closure.meta["source"] == "replay"
    assert (closure.meta["dt_control"], closure.meta["dt_plant"]) == (0.2, 0.02)
    assert closure.meta["thrust_gains"] == [1.0, 1.0, 1.0, 1.0] and closure.meta["params"]["m11"] == 12.0
    st = closure.table("state")
    assert len(st) == 30 and st.index[1] - st.index[0] == pytest.approx(0.2)  # floor(5.9 / 0.2) + 1 steps
    assert closure.meta["t0_ns"] == 123
    # commands held for 0.2 s still track the log closely: the loop ran at the period it was given
    assert res.closure_error_m < 0.01
    assert res.info["duration_s"] == pytest.approx(29 * 0.2)
    assert (res.info["current"], res.info["disturbance"], res.info["w_bar_mode"]) == ("lumped", "reconstructed",
                                                                                      "deployed")
    assert "current_estimate" not in res.info
    assert res.info["observed_w_bar"] == pytest.approx(np.hypot(res.disturbance["X"], res.disturbance["Y"]).max() / 12.0)
    assert res.info["w_bar"] == res.info["observed_w_bar"]  # no CBF among the runs: the observed bound
    assert res.info["window_s"] == res.info["reconstruction"]["window_s"]
    assert seen and seen[-1] == pytest.approx(1.0) and all(0 <= f <= 1 for f in seen)
    assert all(b >= a for a, b in zip(seen, seen[1:]))
    named = cf.replay_closed_loop(rec, ("baseline",), logged_controller="baseline", source="boat 3")
    assert named.source == "boat 3" and named.runs["closure"].meta["replayed"] == "boat 3"
    assert "current_estimate" in named.info and named.info["current"] == "estimated"


def test_a_given_initial_state_starts_every_run(run):
    x0 = [0.5, -0.3, 0.2, 0.0, 0.0, 0.0]
    res = cf.replay_closed_loop(run, ("baseline",), logged_controller="baseline", x0=x0)
    assert res.runs["closure"].table("state").iloc[0].to_numpy() == pytest.approx(x0)
    default = cf.replay_closed_loop(run, ("baseline",), logged_controller="baseline")
    assert default.runs["closure"].table("state").iloc[0].to_numpy() == pytest.approx(
        run.table("state").iloc[0].to_numpy())


def test_an_ensemble_replays_every_member_with_its_own_parameters(run):
    pfile = ParameterFile(VesselParams(), cov_names=("m11", "d11"), cov=np.diag([0.5**2, 0.3**2]))
    res = cf.replay_closed_loop(run, ("baseline",), logged_controller="baseline", parameters=pfile, ensemble=3,
                                seed=5)
    table = res.ensemble
    assert list(table["member"]) == [0, 1, 2] and set(table["controller"]) == {"baseline"}
    assert len(set(table["m11"])) == 3 and res.info["ensemble_seed"] == 5
    # each member's closure run had its own model: its own closure error, all near the nominal one
    assert len(set(table["closure_error_m"])) == 3
    assert res.info["closure_error_band95_m"][0] <= res.info["closure_error_median_m"] <= \
        res.info["closure_error_band95_m"][1]
    from fieldkit.replay.ensemble import draw_parameter_sets

    assert list(table["m11"]) == [m.drawn["m11"] for m in draw_parameter_sets(pfile, 3, 5)]  # drawn with the seed
    default = cf.replay_closed_loop(run, ("baseline",), logged_controller="baseline", parameters=pfile, ensemble=2)
    assert default.info["ensemble_seed"] == 0
    assert list(default.ensemble["m11"]) == [m.drawn["m11"] for m in draw_parameter_sets(pfile, 2, 0)]
    with pytest.raises(ConfigError, match="covariance"):
        cf.replay_closed_loop(run, ("baseline",), logged_controller="baseline", ensemble=2)


def test_the_logged_controller_defaults_to_the_one_the_recording_names(run):
    assert run.meta["controller"] == "baseline"
    res = cf.replay_closed_loop(run, ("baseline",))
    assert res.logged_controller == "baseline" and res.t_start_s == 0.0
    assert res.runs["closure"].meta["controller"] == "baseline"
    windowed = cf.replay_closed_loop(run, ("baseline",), window_s=1.5)
    assert windowed.info["window_s"] == windowed.info["reconstruction"]["window_s"] == (1.5, 1.5)


def test_a_log_on_a_later_clock_replays_the_same_and_keeps_its_times(run):
    late = Recording({k: v.set_axis(v.index + 100.0) for k, v in run.tables.items()}, run.meta)
    now = cf.replay_closed_loop(run, ("baseline",))
    then = cf.replay_closed_loop(late, ("baseline",))
    assert then.closure_error_m == pytest.approx(now.closure_error_m, rel=1e-6, abs=1e-9)
    st = then.runs["closure"].table("state")
    assert st.index[0] == pytest.approx(100.0) and st.index[-1] == pytest.approx(105.9)
    np.testing.assert_allclose(st.to_numpy(), now.runs["closure"].table("state").to_numpy(), atol=1e-9)
    assert then.runs["closure"].table("reference").index[0] == pytest.approx(100.0)


def test_the_thrust_gains_of_the_parameter_file_are_the_replayed_boats(run):
    weak = ParameterFile(VesselParams(), thrust_gains=(0.5, 0.5, 1.0, 1.0))
    res = cf.replay_closed_loop(run, ("baseline",), logged_controller="baseline", parameters=weak)
    assert res.runs["closure"].meta["thrust_gains"] == [0.5, 0.5, 1.0, 1.0]
    plain = cf.replay_closed_loop(run, ("baseline",), logged_controller="baseline")
    # the same command pushes half as hard in surge: τ̂ takes up the difference, so the closure stays on the log
    assert res.disturbance["X"].abs().mean() != pytest.approx(plain.disturbance["X"].abs().mean(), rel=0.05)
    assert res.closure_error_m < 0.005


def test_the_twin_calibration_of_a_replay_is_this_pipeline_on_its_twins(run):
    """``calibrate=K``: K twins of the trial, each replayed by this very pipeline; the trial's closure error over the
    twins' median is the calibration ratio. The log is the PD baseline's, named as an NMPC so that the baseline
    is a counterfactual to band; 6 s at a 0.2 s control period keeps the NMPC's part to a few seconds."""
    from fieldkit.replay.calibrate import twin_calibration
    from fieldkit.replay.lockstep import replay_lockstep

    seen: list[float] = []
    kw = {"t_start_s": 1.0, "dt_plant": 0.02, "dt_control": 0.2}
    res = cf.replay_closed_loop(run, ("baseline",), logged_controller="mpc", calibrate=2, seed=3,
                                progress=seen.append, **kw)
    cal = res.info["calibration"]
    plain = cf.replay_closed_loop(run, ("baseline",), logged_controller="mpc", seed=3, **kw)
    assert "calibration" not in plain.info and res.closure_error_m == plain.closure_error_m
    direct = twin_calibration(run, plain, parameters=ParameterFile(VesselParams()), controllers=("baseline",),
                              logged_controller="mpc", k=2, seed=3, replay=replay_lockstep, **kw)
    assert cal == direct.to_dict()
    assert cal["twins"] == 2
    assert cal["closure_ratio"] == pytest.approx(res.closure_error_m / cal["twin_closure_error_m"])
    band = cal["differences"]["baseline"]
    assert res.differences["baseline"]["band_method"] == "twin calibration"
    assert res.differences["baseline"]["band95"] == {"mae_pct": band["mae_pct"]["band95"],
                                                     "effort_pct": band["effort_pct"]["band95"]}
    # the replay is the first half of the progress, its twins the second; it ends at 1
    half = seen.index(max(f for f in seen if f <= 0.5 + 1e-12))
    assert seen[half] == pytest.approx(0.5) and all(0.5 - 1e-12 <= f <= 1.0 + 1e-12 for f in seen[half:])
    assert seen[-1] == pytest.approx(1.0) and all(b >= a - 1e-12 for a, b in zip(seen, seen[1:]))
