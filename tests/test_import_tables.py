"""``fieldkit import`` writes its tables without pandas: the same files as the DataFrame path, byte for byte.

The command reads a recording into NumPy columns (:func:`fieldkit.io.importer.read_tables`) and writes
them with pyarrow alone (:func:`fieldkit.io.export.write_import`); the library's
:func:`~fieldkit.io.export.export_tables` of :func:`~fieldkit.io.open_recording` writes DataFrames with
``DataFrame.to_parquet``. Both must give the same files (parquet and audit.json), for the bundled
recordings (every role, string and boolean columns, a disturbance joined from two topics) and a real bag.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fieldkit.io.export import export_tables, write_import
from fieldkit.io.imported import finite_table, outer_join
from fieldkit.io.importer import open_recording, read_tables
from fieldkit.recording.table import Columns, write_parquet

ROOT = Path(__file__).resolve().parents[1]
RECORDINGS = [ROOT / "recordings" / "paper_run", ROOT / "recordings" / "excitation_run.mcap",
              ROOT / "tests" / "data" / "real" / "robot_localization_jackal_test2.bag"]


def _hashes(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


@pytest.mark.parametrize("recording", RECORDINGS, ids=lambda p: p.name)
def test_the_import_writes_the_files_the_dataframe_path_writes(recording, tmp_path):
    light = write_import(read_tables(recording), tmp_path / "light")
    frames = export_tables(open_recording(recording), tmp_path / "frames")
    assert light == frames.__class__(tmp_path / "light", *[getattr(frames, f) for f in
                                                          ("rows", "columns", "duration_s", "files", "findings",
                                                           "capabilities")])
    assert _hashes(tmp_path / "light") == _hashes(tmp_path / "frames")
    assert set(_hashes(tmp_path / "light")) == {*light.files, ".fieldkit"} and len(light.files) >= 4  # + the marker


def test_a_bag_with_holes_and_nan_thrust_gives_the_same_files(tmp_path):
    """NaN (a hole in the aligned table, a NaN thrust blanked by the audit) is stored as pandas stores it: a null."""
    from bags import float32_array, odom_stream, write_mcap

    from fieldkit.io.readers.typestores import default_store

    st = default_store("cdr")
    topic, msgtype, msgs = odom_stream(st, n=120)
    odom = (topic, msgtype, msgs[:40] + msgs[70:])  # a 3 s hole: NaN rows in aligned.parquet
    thrust = ("/vessel/thrusters", "std_msgs/msg/Float32MultiArray",
              [(10**18 + k * 10**8 + 3, float32_array(st, [1.0, np.nan if k % 7 == 0 else 2.0, 3.0, 4.0]))
               for k in range(120)])
    bag = write_mcap(tmp_path / "holes.mcap", [odom, thrust])
    light = write_import(read_tables(bag), tmp_path / "light")
    export_tables(open_recording(bag), tmp_path / "frames")
    aligned = pd.read_parquet(tmp_path / "light" / "aligned.parquet")
    assert aligned["x"].isna().any() and not aligned["valid"].all() and "nonfinite" in {f["kind"] for f in light.findings}
    assert _hashes(tmp_path / "light") == _hashes(tmp_path / "frames")


def test_write_parquet_writes_what_to_parquet_writes_for_every_column_kind(tmp_path):
    rng = np.random.default_rng(7)
    n = 9
    t = np.array([0.0, 0.1, 0.1, 0.3, 0.2, 0.5, 0.6, 0.7, 0.8])  # out of order and repeated: sorted stably
    data = {"x": rng.normal(size=n), "f": rng.normal(size=n).astype(np.float32), "i": np.arange(n, dtype=np.int32),
            "u8": np.arange(n, dtype=np.uint8), "ok": rng.random(n) > 0.5, "k": np.arange(n, dtype=np.int64),
            "status": np.array(["ok", None, "ü", "", "a b", "ok", "x" * 40, "ok", "z"], dtype=object)}
    data["x"][3] = np.nan
    table = Columns(t, data).normalized()
    assert np.all(np.diff(table.t_s) >= 0) and list(table.data["i"][:5]) == [0, 1, 2, 4, 3]
    write_parquet(table, tmp_path / "light.parquet")
    df = table.to_frame()
    df.to_parquet(tmp_path / "frame.parquet", use_dictionary=[c for c in df.columns if df[c].dtype.kind != "f"])
    assert (tmp_path / "light.parquet").read_bytes() == (tmp_path / "frame.parquet").read_bytes()
    back = pd.read_parquet(tmp_path / "light.parquet")
    pd.testing.assert_frame_equal(back, pd.read_parquet(tmp_path / "frame.parquet"))
    assert back.index.name == "t_s" and back["status"].isna().tolist() == [v is None for v in data["status"]]


def test_a_column_pyarrow_alone_does_not_write_goes_through_pandas(tmp_path):
    table = Columns(np.arange(3.0), {"mixed": np.array([1.5, "a", None], dtype=object), "x": np.ones(3)})
    with pytest.raises(Exception) as pandas_says:  # pyarrow cannot store this column; pandas says so, not fieldkit
        table.to_frame().to_parquet(tmp_path / "frame.parquet")
    with pytest.raises(type(pandas_says.value)):
        write_parquet(table, tmp_path / "light.parquet")


def test_finite_table_blanks_nan_inf_and_absurd_values_as_the_dataframe_rule_did():
    findings: list = []
    table = Columns(np.arange(4.0), {"f1": np.array([1.0, np.inf, 2.0, 3.0]), "n": np.array([1, 2, 3, 4]),
                                     "f2": np.array([1e13, 0.0, 0.0, np.nan]), "s": np.array(list("abcd"), object)})
    out = finite_table("thrust", table, findings)
    np.testing.assert_array_equal(out.data["f1"], [1.0, np.nan, 2.0, 3.0])
    np.testing.assert_array_equal(out.data["f2"], [np.nan, 0.0, 0.0, np.nan])
    assert out.data["n"].dtype == np.float64 and list(out.data["s"]) == list("abcd")  # numbers float, text kept
    assert [f.detail for f in findings] == ["thrust: 3 of 4 samples hold NaN/Inf or values beyond 1e+12 (f1, f2); "
                                            "those values are treated as missing"]
    assert finite_table("imu", Columns(np.arange(2.0), {"a": np.ones(2)}), findings).data["a"] is not None
    assert len(findings) == 1  # a clean table gets no finding


@pytest.mark.parametrize("t_right", [[0.0, 0.1, 0.2], [0.0, 0.15, 0.2, 0.4]])
def test_outer_join_is_the_dataframe_outer_join(t_right):
    left = Columns(np.array([0.0, 0.1, 0.2]), {"X": np.array([1.0, 2.0, 3.0])})
    right = Columns(np.array(t_right), {"uc": np.arange(len(t_right), dtype=float)})
    got = outer_join(left, right).to_frame()
    pd.testing.assert_frame_equal(got, left.to_frame().join(right.to_frame(), how="outer"))


def test_the_compiled_parquet_writer_writes_what_pyarrow_parquet_writes(tmp_path):
    """write_parquet skips pyarrow.parquet (and its file systems): the writer it wraps gives the same bytes."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from fieldkit.recording.table import _write_table

    x = np.array([0.5, np.nan, 2.0])
    table = pa.Table.from_arrays([pa.array(x, from_pandas=True), pa.array(np.arange(3)), pa.array(["a", None, "c"],
                                                                                                  pa.large_string())],
                                 names=["x", "k", "s"], metadata={b"pandas": b"{}"})
    assert _write_table(table, tmp_path / "compiled.parquet", ["k", "s"])  # the fast path is there in this pyarrow
    pq.write_table(table, tmp_path / "public.parquet", compression="snappy", use_dictionary=["k", "s"])
    assert (tmp_path / "compiled.parquet").read_bytes() == (tmp_path / "public.parquet").read_bytes()
    assert pq.read_table(tmp_path / "compiled.parquet").column("x").null_count == 1
