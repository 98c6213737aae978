"""identify(): recovery, calibrated intervals, identifiability warnings, bad input, results and files."""

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from fieldkit.control.base import HeldController
from fieldkit.control.excitation import ExcitationController, excitation_signal
from fieldkit.errors import SysidError
from fieldkit.io.writers.noise import add_odometry_noise
from fieldkit.model.params import HYDRO_NAMES, VesselParams
from fieldkit.recording.recording import Recording
from fieldkit.sim import get_scenario, simulate
from fieldkit.sysid import FitResult, identify

TRUE = VesselParams().to_vector()[:6]
REPO = Path(__file__).resolve().parents[1]


def _excitation(duration, seed, scale, params=None):
    return simulate(ExcitationController(duration, seed=seed, params=params), get_scenario("excitation", scale),
                    duration_s=duration, seed=seed, params=params)


@pytest.fixture(scope="module")
def calm():
    """Noise-free: no disturbance, no odometry noise, a boat that is not the paper's."""
    truth = VesselParams(m11=13.0, m22=22.0, m33=1.7, d11=5.0, d22=9.0, d33=1.2)
    return _excitation(360.0, 21, 0.0, truth), truth


@pytest.fixture(scope="module")
def noisy():
    """Calm-day disturbances (scale 0.3) and SLAM-like odometry noise."""
    return add_odometry_noise(_excitation(600.0, 1, 0.3), seed=40)


@pytest.fixture(scope="module")
def no_sway():
    t, f = excitation_signal(300.0, 0.1, seed=3)
    f[:, 2:] = 0.0  # only the longitudinal thrusters: no sway force at all
    rec = simulate(HeldController(t, f, name="no-sway"), get_scenario("excitation", 0.3), duration_s=300.0, seed=3)
    return add_odometry_noise(rec, seed=30)


def test_noise_free_recording_recovers_all_six_parameters(calm):
    rec, truth = calm
    res = identify(rec)
    est = np.array([res[n].value for n in HYDRO_NAMES])
    np.testing.assert_allclose(est, truth.to_vector()[:6], rtol=1e-3)
    assert res.params.a_d == truth.a_d and res.params.f_max == truth.f_max
    assert res.warnings == () and res.poorly_identifiable == ()
    # the identified model reproduces the held-back run; the paper's parameters do not
    v = res.validation
    assert v.windows == 4 and max(v.nrmse.values()) < 1e-3 and v.sim_mae_m < 1e-3
    assert v.baseline_sim_mae_m > 100 * v.sim_mae_m
    backend = res.info["backend"]
    assert backend == "compiled C" or backend.startswith("casadi interpreter ("), backend


def test_noise_free_recording_with_geometry_and_gains(calm):
    rec, truth = calm
    res = identify(rec, fit_geometry=True, fit_thrust_gains=True)
    assert res.names == (*HYDRO_NAMES, "a_d", "b_d", "g2", "g3", "g4")
    np.testing.assert_allclose([res[n].value for n in ("a_d", "b_d")], [truth.a_d, truth.b_d], rtol=1e-3)
    np.testing.assert_allclose(res.thrust_gains, 1.0, atol=1e-3)
    np.testing.assert_allclose([res[n].value for n in HYDRO_NAMES], truth.to_vector()[:6], rtol=2e-3)


def test_noisy_recording_true_values_inside_the_95_percent_intervals(noisy):
    res = identify(noisy)
    for name, true in zip(HYDRO_NAMES, TRUE):
        e = res[name]
        assert e.ci95[0] <= true <= e.ci95[1], (name, e)
        assert abs(e.value / true - 1) < 0.02
        # the white-residual textbook error is far too small under correlated residuals
        assert e.std > 1.5 * e.std_iid
    assert res.poorly_identifiable == ()
    corr = np.array(res.corr)
    np.testing.assert_allclose(np.diag(corr), 1.0)
    assert np.all(np.abs(corr) <= 1 + 1e-12)
    v = res.validation
    assert 0 < v.nrmse["u"] < 0.5 and v.sim_mae_m < 1.0
    assert res.info["segments"] == 24 and res.info["samples"] == 4800


def test_robust_loss_runs_and_agrees(noisy):
    res = identify(noisy, loss="soft_l1")
    for name, true in zip(HYDRO_NAMES, TRUE):
        assert abs(res[name].value / true - 1) < 0.02
    with pytest.raises(SysidError, match="unknown loss"):
        identify(noisy, loss="l3")


def test_run_without_sway_excitation_flags_m22_and_d22(no_sway):
    res = identify(no_sway)
    assert {"m22", "d22"} <= set(res.poorly_identifiable)
    assert any("sway axis is hardly excited" in w and "m22 and d22" in w for w in res.warnings)
    # not a confident wrong number: the intervals still hold the truth
    for name in ("m22", "d22"):
        e = res[name]
        assert e.ci95[0] <= TRUE[HYDRO_NAMES.index(name)] <= e.ci95[1]


def test_bad_input(calm):
    rec, _ = calm
    with pytest.raises(SysidError, match="no thrust"):
        identify(Recording({"state": rec.table("state")}))
    with pytest.raises(SysidError, match="too short"):
        identify(rec.window(0, 30.0))
    st = rec.table("state").copy()
    st.iloc[1000:1025, 4] = np.nan
    res = identify(rec.with_tables(state=st))
    assert any("25 of 3600 state samples have NaN" in w for w in res.warnings)
    np.testing.assert_allclose([res[n].value for n in HYDRO_NAMES], calm[1].to_vector()[:6], rtol=1e-3)


def test_result_tables_json_and_parameter_file(calm, tmp_path):
    rec, truth = calm
    res = identify(rec)
    assert isinstance(res, FitResult)
    df = res.to_pandas()
    assert list(df.index) == list(HYDRO_NAMES)
    assert {"value", "std", "ci95_lo", "ci95_hi", "rel_std", "initial", "std_iid", "at_bound"} <= set(df.columns)
    d = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    assert set(d["params"]["m11"]) == {"value", "std", "ci95"}
    assert set(d["validation"]) >= {"nrmse", "sim_mae_m", "baseline_sim_mae_m"}
    assert set(d["validation"]["nrmse"]) == {"u", "v", "r"}
    path = res.save(tmp_path / "params.toml", source="test")
    assert VesselParams.load(path) == res.params
    data = tomllib.loads(path.read_text())
    assert data["sysid"]["ci95"]["d22"] == [res["d22"].ci95[0], res["d22"].ci95[1]]
    with pytest.raises(AttributeError):
        res.params = truth
    with pytest.raises(ValueError):
        res.cov[0, 0] = 1.0


def test_sample_excitation_recording_identifies_within_two_percent():
    """The bundled excitation run (simulated with the paper's parameters) identifies to within 2 %, with
    standard errors that fit the distance to the truth.

    Checked against the truth, not against themselves (an estimate always lies inside its own interval): the
    error is a plausible draw from the reported spread, and the interval is narrow enough to say something.
    One run's 95 % intervals miss the truth now and then (this run's m33 interval, [1.501, 1.533], excludes
    1.5 at z = 2.25); their coverage is pinned over a seeded Monte Carlo in tests/test_coverage_intervals.py.
    """
    from fieldkit.io import open_recording

    rec = open_recording(REPO / "recordings" / "excitation_run.mcap")
    res = identify(rec)
    for name, true in zip(HYDRO_NAMES, TRUE):
        e = res[name]
        assert abs(e.value / true - 1) < 0.02, (name, e)
        # six parameters of one run: |z| > 3.5 has a chance of 0.3 % under calibrated errors; an std several
        # times too small (an uncorrected white-residual error) puts the 1 % errors of this run beyond it
        assert abs(e.value - true) <= 3.5 * e.std, (name, e, (e.value - true) / e.std)
        # informative: narrower than the 2 % band the estimate is known to be within, on both sides of it
        assert e.ci95[1] - e.ci95[0] < 0.04 * true, (name, e)


def test_ill_conditioning_names_the_parameters_it_cannot_separate():
    from fieldkit.sysid.covariance import identifiability_warnings, sandwich_covariance

    rng = np.random.default_rng(0)
    G, M = 12, 90
    base = rng.normal(size=(G, 3, M))
    # the third parameter's sensitivity is the first one's: only their sum is determined
    jac = np.concatenate([base, base[:, :1] * (1 + 1e-7)], axis=1)
    res = rng.normal(size=(G, M))
    cov = sandwich_covariance(jac, res, np.array([False] + [True] * (G - 1)))
    warnings, weak = identifiability_warnings(("a", "b", "c", "d"), np.ones(4), cov)
    assert {"a", "d"} <= weak and "b" not in weak and "c" not in weak
    assert any("ill-conditioned" in w and "a, d" in w for w in warnings)
    assert np.all(cov.dof >= 1) and np.all(cov.dof <= G - 1)


def test_closed_loop_tracking_run_warns_instead_of_failing():
    """The bundled paper run (NMPC tracking, barely any surge excitation) must not end in a diverged fit:
    it returns estimates with the non-identifiable parameters named."""
    from fieldkit.io import open_recording

    res = identify(open_recording(REPO / "recordings" / "paper_run"))
    assert {"m11", "d11"} <= set(res.poorly_identifiable)
    assert any("surge axis is hardly excited" in w for w in res.warnings)
    assert all(np.isfinite(res[name].value) for name in HYDRO_NAMES)
