"""The edges of :meth:`Recording.aligned` pinned by hand-made tables.

What a user relies on: no row is invented past the end of a signal and
marked valid, of samples with equal stamps the last one wins, holes longer
than the limit are not bridged, and a thrust is held (zero-order), not
interpolated. Every expected value is read off the input tables by hand.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fieldkit.io.align import resample
from fieldkit.io.recording import Recording


def _state(t, x=None) -> pd.DataFrame:
    t = np.asarray(t, float)
    x = t.copy() if x is None else np.asarray(x, float)
    zero = 0.0 * t
    return pd.DataFrame({"x": x, "y": 2.0 * t, "psi": zero, "u": zero + 1.0, "v": zero, "r": zero}, index=t)


def _thrust(t, f1) -> pd.DataFrame:
    t = np.asarray(t, float)
    return pd.DataFrame({"f1": np.asarray(f1, float), "f2": 0.0 * t, "f3": 0.0 * t, "f4": 0.0 * t}, index=t)


def _ref_col(al: pd.DataFrame, name: str) -> pd.Series:
    """The aligned reference column (``reference_x``, or ``ref_x`` in older versions)."""
    for col in (f"reference_{name}", f"ref_{name}"):
        if col in al:
            return al[col]
    raise AssertionError(f"no aligned reference column for {name!r} in {list(al.columns)}")


def test_no_row_past_the_last_state_sample():
    # state at 1 Hz from 0 to 4 s, asked at 2 Hz: rows 0, 0.5, ..., 4.0 -- nine, none after 4 s
    al = Recording({"state": _state(np.arange(5.0))}).aligned(2.0)
    np.testing.assert_allclose(al.index.to_numpy(), np.arange(9) * 0.5)
    np.testing.assert_allclose(al["x"].to_numpy(), np.arange(9) * 0.5)  # x = t, linear
    assert al["valid"].all()


def test_reference_that_ends_early_is_not_extrapolated():
    # the state runs 0..6 s, the reference only 0..3 s: from 3.5 s on there is no reference
    t = np.arange(7.0)
    ref = _state(np.arange(4.0), x=10.0 + np.arange(4.0))
    al = Recording({"state": _state(t), "reference": ref}).aligned(2.0)
    late = al.index.to_numpy() > 3.0 + 1e-9
    assert late.sum() == 6  # 3.5, 4.0, ..., 6.0
    assert _ref_col(al, "x")[late].isna().all()
    assert not al.loc[late, "valid"].any()
    # inside its span it is linear: 10 + t; at exactly its last sample (3.0 s) it is still backed by data
    np.testing.assert_allclose(_ref_col(al, "x")[~late].to_numpy(), 10.0 + al.index[~late].to_numpy())
    assert al.loc[~late, "valid"].all()


def test_reference_that_starts_late_is_not_extrapolated_backwards():
    ref = _state(np.arange(2.0, 7.0), x=np.arange(2.0, 7.0))
    al = Recording({"state": _state(np.arange(7.0)), "reference": ref}).aligned(1.0)
    np.testing.assert_array_equal(al["valid"].to_numpy(), [False, False, True, True, True, True, True])
    assert _ref_col(al, "x").iloc[:2].isna().all()


def test_thrust_is_held_after_its_last_sample_only_within_the_gap_limit():
    # thrust at 10 Hz until 1.0 s (f1 = 10 t), state until 3 s; hold limit 0.5 s (the default floor)
    t_state = np.round(np.arange(31) * 0.1, 10)
    t_thr = np.round(np.arange(11) * 0.1, 10)
    rec = Recording({"state": _state(t_state), "thrust": _thrust(t_thr, 10.0 * t_thr)})
    al = rec.aligned(10.0)
    t = al.index.to_numpy()
    held = (t > 1.0 + 1e-9) & (t <= 1.5 + 1e-9)
    beyond = t > 1.5 + 1e-9
    # within 0.5 s of the last command it is held at its value 10 N; after that, no thrust and not valid
    np.testing.assert_allclose(al.loc[held, "f1"], 10.0)
    assert al.loc[beyond, "f1"].isna().all() and not al.loc[beyond, "valid"].any()
    assert al.loc[~beyond, "valid"].all()
    # zero-order hold between samples at 20 Hz: 0.05 s shows the 0.0 s command, not 0.5 N
    al20 = rec.aligned(20.0)
    assert al20["f1"].iloc[1] == pytest.approx(0.0) and al20["f1"].iloc[3] == pytest.approx(1.0)


def test_of_equal_stamps_the_last_sample_is_kept():
    # two state samples at t = 1 s: x = 5 then x = 7; the aligned row at 1 s must be 7, and 1.5 s halfway to x(2) = 9
    t = np.array([0.0, 1.0, 1.0, 2.0, 3.0])
    x = np.array([0.0, 5.0, 7.0, 9.0, 11.0])
    al = Recording({"state": _state(t, x)}).aligned(2.0)
    np.testing.assert_allclose(al["x"].to_numpy(), [0.0, 3.5, 7.0, 8.0, 9.0, 10.0, 11.0])
    # the same for a held command: f1 = 1 then 4 at t = 1 s -> 4 from 1 s on
    thr = _thrust(t, [0.0, 1.0, 4.0, 2.0, 2.0])
    al = Recording({"state": _state(np.arange(4.0)), "thrust": thr}).aligned(1.0)
    np.testing.assert_allclose(al["f1"].to_numpy(), [0.0, 4.0, 2.0, 2.0])


def test_resample_edges_by_hand():
    t = np.array([0.0, 1.0, 1.0, 2.0, 5.0])
    v = np.array([0.0, 1.0, 3.0, 4.0, 7.0])
    t_new = np.array([-0.5, 0.0, 0.5, 1.0, 1.5, 3.0, 5.0, 5.5])
    lin, ok = resample(t, v, t_new, max_gap_s=2.0)
    # before the first / after the last sample: nothing; 2..5 s is a 3 s hole (> 2 s): not bridged;
    # at 1.0 the duplicate keeps 3.0, so 0.5 lies halfway between 0 and 3 and 1.5 between 3 and 4
    np.testing.assert_array_equal(ok, [False, True, True, True, True, False, True, False])
    np.testing.assert_allclose(lin[ok], [0.0, 1.5, 3.0, 3.5, 7.0])
    assert np.isnan(lin[~ok]).all()
    held, ok = resample(t, v, t_new, max_gap_s=2.0, method="previous")
    # the hold bridges up to 2 s after a sample: 3.0 is 1 s after the 2.0 sample; 5.5 is 0.5 s after the last
    np.testing.assert_array_equal(ok, [False, True, True, True, True, True, True, True])
    np.testing.assert_allclose(held[ok], [0.0, 0.0, 3.0, 3.0, 4.0, 7.0, 7.0])


def test_non_finite_samples_are_holes():
    t = np.arange(6.0)
    v = np.array([0.0, 1.0, np.nan, np.inf, 4.0, 5.0])
    lin, ok = resample(t, v, t, max_gap_s=1.5)
    # the hole from 1 s to 4 s (3 s) is longer than 1.5 s: 2 s and 3 s are missing, not interpolated
    np.testing.assert_array_equal(ok, [True, True, False, False, True, True])
    np.testing.assert_allclose(lin[ok], [0.0, 1.0, 4.0, 5.0])
    bridged, ok = resample(t, v, t, max_gap_s=3.0)
    assert ok.all()
    np.testing.assert_allclose(bridged, [0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
