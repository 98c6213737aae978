"""The audit's NaN/Inf check over the fields that lie side by side in every message (issue 20).

``fieldkit import`` decodes an Odometry as read-only views of its messages' byte matrix: the pose, the
two covariances and the twist are 85 float64 fields next to each other in every row. The audit clears
them with one sum over that run (``fieldkit.recording.arrays.side_by_side_runs``) instead of one per
column; these tests hold the answer (rows, names, no warning) to a check of every value one by one, on a
real recording with planted NaN and Inf and on random layouts with a planted value anywhere.
"""

from __future__ import annotations

import warnings

import numpy as np
from bags import odometry, write_mcap

from fieldkit.io.audit import audit_topic
from fieldkit.io.decode.topic import decode_valid
from fieldkit.io.readers.raw import open_raw
from fieldkit.io.readers.typestores import default_store
from fieldkit.recording.arrays import side_by_side_runs

N = 120
T0 = 10**18


def _truth(columns, n):
    """Rows holding a non-finite value and the names of the columns with one, value by value."""
    bad = np.zeros(n, bool)
    names = []
    for name, col in columns.items():
        a = np.asarray(col)
        if a.dtype.kind != "f" or len(a) != n:
            continue
        rows = ~np.isfinite(np.array(a, copy=True).reshape(n, -1)).all(axis=1)
        if rows.any():
            bad |= rows
            names.append(name)
    return int(bad.sum()), names


def _odometry_views(tmp_path, plant):
    store = default_store("cdr")
    msgs = []
    for i in range(N):
        msg = odometry(store, T0 + i * 10**8 + 7, 0.5 * i)
        plant(i, msg)
        msgs.append((T0 + i * 10**8, msg))
    path = write_mcap(tmp_path / "run.mcap", [("/vessel/odom", "nav_msgs/msg/Odometry", msgs)], compression="")
    rt = open_raw(path).read(["/vessel/odom"])["/vessel/odom"]
    return rt, decode_valid(rt, views=True).columns


def _audit(rt, cols):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an overflowing sum must not warn
        return audit_topic("/vessel/odom", "nav_msgs/msg/Odometry", rt.log_time_ns, cols["header.stamp"], cols)


def test_an_odometry_is_one_run_that_reads_exactly_its_fields(tmp_path):
    rt, cols = _odometry_views(tmp_path, lambda i, msg: None)
    runs = side_by_side_runs(cols, N)
    wide = [(view, names) for view, names in runs if len(names) > 1]
    assert len(wide) == 1
    view, names = wide[0]
    assert view.shape == (N, 85) and not view.flags.writeable
    assert names[0] == "pose.pose.position.x" and names[-1] == "twist.covariance"
    np.testing.assert_array_equal(view, np.column_stack([np.asarray(cols[c]).reshape(N, -1) for c in names]))
    st, fs = _audit(rt, cols)
    assert st.nonfinite_rows == 0 and "nonfinite" not in {f.kind for f in fs}


def test_planted_nan_and_inf_in_a_run_are_found_by_row_and_name(tmp_path):
    def plant(i, msg):
        if i == 17:
            msg.pose.covariance[5] = np.nan
        if i in (40, 41):
            msg.twist.twist.linear.x = np.inf if i == 40 else -np.inf  # +Inf and -Inf: a NaN sum
        if i == 90:
            msg.pose.pose.orientation.w = 1.7e308  # finite, but the run's sum overflows with the next two
            msg.twist.twist.angular.z = 1.7e308
            msg.pose.pose.position.z = 1.7e308

    rt, cols = _odometry_views(tmp_path, plant)
    st, fs = _audit(rt, cols)
    assert (st.nonfinite_rows, ) == (3, )
    detail = next(f.detail for f in fs if f.kind == "nonfinite")
    assert detail == "3 of 120 messages hold NaN/Inf (pose.covariance, twist.twist.linear.x)"
    assert _truth(cols, N) == (3, ["pose.covariance", "twist.twist.linear.x"])
    copied = decode_valid(rt).columns  # the same audit from copies, one column per array
    assert _audit(rt, copied)[0].nonfinite_rows == 3


def test_random_layouts_give_the_value_by_value_answer():
    rng = np.random.default_rng(2026)
    for case in range(300):
        n = int(rng.integers(1, 40))
        kinds = rng.choice(["f8", "f8", "f8", "f4", "i4", "gap"], size=int(rng.integers(1, 9)))
        widths = rng.integers(1, 5, size=len(kinds))
        sizes = [4 if k in ("i4", "gap") else int(k[1]) * int(w) for k, w in zip(kinds, widths)]
        row = sum(sizes) + int(rng.integers(0, 9))
        mat = np.zeros((n, row), np.uint8)
        cols, at = {}, 0
        for j, (kind, width, size) in enumerate(zip(kinds, widths, sizes)):
            if kind == "gap":
                at += size
                continue
            dtype = np.dtype(kind)
            shape = (n,) if kind == "i4" or width == 1 and rng.random() < 0.5 else (n, int(size // dtype.itemsize))
            view = np.ndarray(shape, dtype, buffer=mat, offset=at,
                              strides=(row,) if len(shape) == 1 else (row, dtype.itemsize))
            if dtype.kind == "f":
                view[...] = rng.normal(size=shape) * 10.0 ** rng.integers(-3, 300 if kind == "f8" else 30, size=shape)
            cols[f"c{j}"] = view
            at += size
        for _ in range(int(rng.integers(0, 4))):  # plant a NaN, +Inf or -Inf somewhere in a float column
            floats = [c for c in cols.values() if c.dtype.kind == "f"]
            if floats:
                target = floats[int(rng.integers(len(floats)))]
                target.reshape(n, -1)[int(rng.integers(n)), int(rng.integers(target.reshape(n, -1).shape[1]))] = \
                    rng.choice([np.nan, np.inf, -np.inf])
        if rng.random() < 0.3:  # a column of its own (a copy) among the views
            cols["own"] = rng.normal(size=(n, 2))
            if rng.random() < 0.5:
                cols["own"][int(rng.integers(n)), 1] = np.nan
        for view, names in side_by_side_runs(cols, n):  # every run reads its columns' values, nothing else
            np.testing.assert_array_equal(view, np.column_stack([cols[c].reshape(n, -1) for c in names]))
        log = T0 + np.arange(n, dtype=np.int64) * 10**8
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            st, fs = audit_topic("/x", "x", log, None, {k: v for k, v in cols.items()})
        want_rows, want_names = _truth(cols, n)
        assert st.nonfinite_rows == want_rows, case
        found = next((f.detail for f in fs if f.kind == "nonfinite"), None)
        if want_rows:
            shown = ", ".join(want_names[:5]) + (" ..." if len(want_names) > 5 else "")
            assert found == f"{want_rows} of {n} messages hold NaN/Inf ({shown})", case
        else:
            assert found is None, case
