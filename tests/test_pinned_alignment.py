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

from fieldkit.recording.align import resample
from fieldkit.recording.recording import Recording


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


def test_aligned_starts_at_the_first_state_sample_and_ends_at_the_last():
    # a run logged from t = 100 s to 102 s at 2 Hz: 5 rows 100.0 .. 102.0, index named t_s
    t = 100.0 + np.arange(5) * 0.5
    al = Recording({"state": _state(t)}).aligned()
    np.testing.assert_allclose(al.index.to_numpy(), t)
    assert al.index.name == "t_s"
    # the default rate is the state's median rate, also for a 1 Hz state
    al1 = Recording({"state": _state(np.arange(4.0))}).aligned()
    assert len(al1) == 4 and al1["valid"].all()


def test_aligned_refuses_what_it_cannot_do():
    from fieldkit.errors import RecordingError

    with pytest.raises(RecordingError, match=r"^cannot align a recording without a state table \(map an odometry "
                                             r"or pose topic\)$"):
        Recording({"thrust": _thrust([0.0, 1.0], [0.0, 1.0])}).aligned()
    with pytest.raises(RecordingError, match=r"^cannot infer an output rate from a state table with fewer than 2 "
                                             r"samples; give rate_hz$"):
        Recording({"state": _state([3.0])}).aligned()
    rec = Recording({"state": _state(np.arange(3.0))})
    for bad in (0.0, -2.0, float("nan"), float("inf")):
        with pytest.raises(RecordingError, match=r"^rate_hz must be a positive number, got "):
            rec.aligned(bad)
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(RecordingError, match=r"^max_gap_s must be a number >= 0, got "):
            rec.aligned(1.0, max_gap_s=bad)
    assert rec.aligned(1.0, max_gap_s=0.0)["valid"].all()  # 0: only exact samples, every row here is one
    assert not rec.aligned(2.0, max_gap_s=0.5)["valid"].all()  # 0.5 s rows fall in 1 s holes, not bridged


def test_max_gap_applies_to_thrust_and_reference_too():
    t = np.arange(7.0)
    keep = np.array([0, 1, 4, 5, 6])  # a 3 s hole in the thrust and the reference
    rec = Recording({"state": _state(t), "thrust": _thrust(t[keep], t[keep]),
                     "reference": _state(t[keep])})
    assert rec.aligned(1.0, max_gap_s=3.5)["valid"].all()
    al = rec.aligned(1.0, max_gap_s=1.5)
    np.testing.assert_array_equal(al["valid"].to_numpy(), [True, True, False, False, True, True, True])
    # in the hole the thrust is held for 1.5 s after its last command (2 s: still 1 N), the reference not at all
    np.testing.assert_allclose(al["f1"].to_numpy(), [0.0, 1.0, 1.0, np.nan, 4.0, 5.0, 6.0])
    assert _ref_col(al, "x").iloc[2:4].isna().all()


def test_a_nan_in_one_state_column_invalidates_the_row_and_headings_stay_wrapped():
    # x has a NaN at t = 2 s (the other columns are fine); the heading crosses +π between 1 s and 3 s
    t = np.arange(5.0)
    st = _state(t)
    st["x"] = [0.0, 1.0, np.nan, 3.0, 4.0]
    st["psi"] = [3.0, 3.1, np.nan, -3.0, -2.9]
    al = Recording({"state": st}).aligned(1.0, max_gap_s=0.5)
    np.testing.assert_array_equal(al["valid"].to_numpy(), [True, True, False, True, True])
    assert np.isnan(al["x"].iloc[2]) and np.isnan(al["psi"].iloc[2])
    assert al["y"].iloc[2] == pytest.approx(4.0)  # y itself has no hole
    # bridging the hole: x linear, psi through ±π (3.1 -> -3.0 + 2π = 3.283, midpoint 3.1917), not through 0
    al = Recording({"state": st}).aligned(1.0, max_gap_s=2.5)
    assert al["valid"].all()
    assert al["x"].iloc[2] == pytest.approx(2.0)
    mid = (3.1 + (-3.0 + 2 * np.pi)) / 2
    assert al["psi"].iloc[2] == pytest.approx(mid - 2 * np.pi if mid > np.pi else mid)


def test_reference_with_only_some_columns():
    # a reference with x, y and u only (no heading): the columns it has are aligned, the others are absent
    t = np.arange(4.0)
    ref = pd.DataFrame({"x": t, "y": 0 * t, "u": 0.5 + 0 * t}, index=t)
    al = Recording({"state": _state(t), "reference": ref}).aligned(1.0)
    np.testing.assert_allclose(_ref_col(al, "u").to_numpy(), 0.5)
    assert not any(c.endswith("_psi") and c != "psi" for c in al.columns)


def test_median_rate_and_default_gap_by_hand():
    from fieldkit.recording.align import default_max_gap, median_rate

    # diffs 0, 0, 1, 1 s: duplicates do not count, the median of the positive ones is 1 s
    assert median_rate(np.array([0, 0, 0, 1, 2])) == 1.0
    assert median_rate(np.array([1.0])) == 0.0 and median_rate(np.array([2.0, 2.0])) == 0.0
    assert default_max_gap(np.arange(5.0)) == 3.0  # 3 intervals of 1 s
    assert default_max_gap(np.arange(50) * 0.1) == 0.5  # 0.3 s, floored at 0.5 s
    assert default_max_gap(np.array([1.0])) == 0.5  # no rate: the floor


def test_resample_single_sample_all_nan_and_bad_method():
    vals, ok = resample([1.0], [5.0], [0.5, 1.0, 1.2, 2.0], 0.5, method="previous")
    np.testing.assert_array_equal(ok, [False, True, True, False])
    np.testing.assert_allclose(vals[ok], [5.0, 5.0])
    vals, ok = resample([1.0], [5.0], [1.0, 1.2], 0.5)
    np.testing.assert_array_equal(ok, [True, False])  # linear: exactly the sample, nothing after it
    vals, ok = resample([0.0, 1.0], [np.nan, np.nan], [0.0, 0.5], 1.0)
    assert ok.dtype == bool and not ok.any() and np.isnan(vals).all()
    vals, ok = resample(np.array([0, 1, 2]), np.array([0, 10, 20]), np.array([0, 1]), 1.0)  # integer input
    assert vals.dtype == float and ok.dtype == bool
    np.testing.assert_allclose(resample([0, 1], [0, 10], [0.25], 1.0)[0], [2.5])
    with pytest.raises(ValueError, match=r"^unknown resampling method 'cubic'$"):
        resample([0.0, 1.0], [0.0, 1.0], [0.5], 1.0, method="cubic")


def test_a_nan_command_is_a_hole_in_the_hold_not_interpolated():
    # f1 = 0, 1, NaN, 3, 4 at 1 Hz, aligned at 2 Hz with holes up to 3 s bridged: the command is held, so
    # 0.5 s shows 0 (not 0.5) and 2.5 s still shows the 1 N of t = 1 s
    t = np.arange(5.0)
    al = Recording({"state": _state(t), "thrust": _thrust(t, [0.0, 1.0, np.nan, 3.0, 4.0])}).aligned(2.0, max_gap_s=3.0)
    np.testing.assert_allclose(al["f1"].to_numpy(), [0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 3.0, 3.0, 4.0])
