"""Turning a recording into identification segments: timebase, thrust hold, gaps, holdout, bad input."""

import numpy as np
import pandas as pd
import pytest

from fieldkit.control.excitation import ExcitationController
from fieldkit.errors import SysidError
from fieldkit.recording.recording import Recording
from fieldkit.sim import get_scenario, simulate
from fieldkit.sysid.equation_error import equation_error
from fieldkit.sysid.prepare import interval_thrust, prepare, smooth_and_differentiate


@pytest.fixture(scope="module")
def calm_run():
    return simulate(ExcitationController(200.0, seed=11), get_scenario("calm"), duration_s=200.0, seed=11)


def _recording(t, state, thrust_t=None, thrust=None):
    st = pd.DataFrame(state, index=pd.Index(t, name="t_s"), columns=["x", "y", "psi", "u", "v", "r"])
    tables = {"state": st}
    if thrust is not None:
        tables["thrust"] = pd.DataFrame(thrust, index=pd.Index(thrust_t, name="t_s"), columns=["f1", "f2", "f3", "f4"])
    return Recording(tables)


def test_segments_and_holdout_of_a_regular_run(calm_run):
    prep = prepare(calm_run, segment_s=20.0, holdout=0.2)
    assert prep.fit.count == 8 and prep.holdout.count == 2
    assert prep.notes == ()
    assert prep.dt_s == pytest.approx(0.1)
    # samples belong to one segment each, in time order, thrust is the logged one
    t = prep.fit.t[prep.fit.mask]
    assert np.all(np.diff(t) > 0) and t[0] == 0.0
    assert prep.fit.t[0, prep.fit.n[0] - 1] == pytest.approx(19.9)
    assert prep.fit.follows.tolist() == [False] + [True] * 7
    np.testing.assert_allclose(prep.fit.F[0, :10], calm_run.table("thrust").to_numpy()[:10], atol=1e-12)
    assert prep.holdout.t[0, 0] == pytest.approx(prep.fit.t[-1, prep.fit.n[-1] - 1] + 0.1)


def test_thrust_is_averaged_over_each_interval():
    t = np.arange(6) * 0.1
    thrust_t = t + 0.02  # stamped 20 ms late
    thrust = np.arange(24, dtype=float).reshape(6, 4)
    F, ok = interval_thrust(t, thrust_t, thrust, max_gap_s=0.5)
    assert not ok[0]  # no thrust received yet
    np.testing.assert_allclose(F[1:], 0.2 * thrust[:-2] + 0.8 * thrust[1:-1])
    # a missing state sample: the interval spans two commands
    F2, ok2 = interval_thrust(np.array([0.0, 0.1, 0.3]), t, thrust, max_gap_s=0.5)
    np.testing.assert_allclose(F2[1], 0.5 * (thrust[1] + thrust[2]))
    assert ok2.all()


def test_nan_samples_are_kept_without_residual_and_reported(calm_run):
    st = calm_run.table("state").copy()
    st.iloc[100:110, 3] = np.nan
    prep = prepare(calm_run.with_tables(state=st))
    assert any("10 of 2000 state samples have NaN" in n for n in prep.notes)
    assert prep.fit.samples == prep.fit.mask.size - (prep.fit.n.max() - prep.fit.n).sum() - 10


def test_gaps_split_the_run(calm_run):
    st = calm_run.table("state")
    keep = np.ones(len(st), bool)
    keep[500:520] = False  # 2 s without state
    prep = prepare(calm_run.with_tables(state=st[keep]), holdout=0.0)
    assert any("split at 1 place" in n for n in prep.notes)
    assert prep.fit.follows.sum() < prep.fit.count - 1
    th = calm_run.table("thrust")
    prep2 = prepare(calm_run.with_tables(thrust=th[(th.index < 60) | (th.index > 61)]), holdout=0.0)
    assert any("split" in n for n in prep2.notes)


def test_bad_input_gives_clear_errors(calm_run):
    no_thrust = Recording({"state": calm_run.table("state")})
    with pytest.raises(SysidError, match="no thrust"):
        prepare(no_thrust)
    with pytest.raises(SysidError, match="too short"):
        prepare(calm_run.window(0, 8.0), segment_s=20.0)
    nan_thrust = calm_run.table("thrust") * np.nan
    with pytest.raises(SysidError, match="no finite samples"):
        prepare(calm_run.with_tables(thrust=nan_thrust))
    with pytest.raises(SysidError, match="lacks column"):
        prepare(calm_run.with_tables(state=calm_run.table("state").drop(columns=["v"])))
    with pytest.raises(SysidError, match="holdout"):
        prepare(calm_run, holdout=1.5)
    bad = calm_run.table("thrust") * 3.0
    assert any("clipped" in n for n in prepare(calm_run.with_tables(thrust=bad)).notes)


def test_equation_error_is_a_close_start_on_a_calm_run(calm_run):
    prep = prepare(calm_run)
    nu, nudot, ok = smooth_and_differentiate(prep.fit)
    assert ok.sum() == (prep.fit.n - 1).sum()
    ee = equation_error(prep.fit, 0.45, 0.9)
    true = np.array([12.0, 24.0, 1.5, 6.0, 8.0, 1.35])
    assert np.all(np.abs(ee.theta / true - 1) < 0.1)
    assert np.all(np.abs(ee.bias) < 0.2)  # no disturbance: biases near zero


def test_savitzky_golay_matches_scipy():
    from scipy.signal import savgol_filter

    from fieldkit.sysid.prepare import savgol_smooth

    y = np.random.default_rng(0).normal(size=(3, 41, 3))
    np.testing.assert_allclose(savgol_smooth(y, 11, 3), savgol_filter(y, 11, 3, axis=1), atol=1e-12)
    t = np.linspace(0, 1, 41)
    cubic = np.stack([1 + t - 2 * t**2 + 0.5 * t**3] * 3, axis=-1)[None]
    np.testing.assert_allclose(savgol_smooth(cubic, 9, 3), cubic, atol=1e-12)  # exact on its own degree
