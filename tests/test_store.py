"""Atomic outputs and stored recordings (fieldkit.atomic.store, fieldkit.jsonutil)."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from fieldkit.atomic.store import atomic_write_text, replace_dir
from fieldkit.atomic.temporaries import TMP_MARK
from fieldkit.errors import ConfigError, RecordingError
from fieldkit.jsonutil import dumps, json_safe
from fieldkit.recording.recording import Finding, Recording
from fieldkit.recording.store import load_recording, save_recording
from fieldkit.results.files import read_result, write_result


def _rec():
    t = pd.Index([0.0, 0.1, 0.2], name="t_s")
    state = pd.DataFrame(np.arange(18.0).reshape(3, 6), index=t, columns=list("x y psi u v r".split()))
    ctrl = pd.DataFrame({"solve_ms": [0.1, 0.2, np.nan], "status": ["ok", "ok", "relaxed"]}, index=t)
    return Recording({"state": state, "controller": ctrl}, {"source": "test", "scale": 1.5, "seed": 3},
                     (Finding("warning", "gap", "/odom", "0.5 s hole"),))


def test_recording_round_trip_keeps_tables_meta_and_findings(tmp_path):
    rec = _rec()
    save_recording(rec, tmp_path / "run")
    back = load_recording(tmp_path / "run")
    pd.testing.assert_frame_equal(back.table("state"), rec.table("state"))
    assert back.table("controller")["status"].tolist() == ["ok", "ok", "relaxed"]
    assert back.meta["scale"] == 1.5 and back.meta["seed"] == 3
    assert back.findings == rec.findings


def test_load_recording_of_a_plain_folder_names_the_problem(tmp_path):
    with pytest.raises(RecordingError, match="not a stored recording"):
        load_recording(tmp_path)


def test_replace_dir_keeps_the_old_folder_when_the_new_one_fails(tmp_path):
    target = tmp_path / "out"
    with replace_dir(target, "recording") as tmp:
        (tmp / "meta.json").write_text("previous")
    with pytest.raises(RuntimeError):
        with replace_dir(target, "recording") as tmp:
            (tmp / "meta.json").write_text("half")
            (tmp / "state.parquet").write_text("half")
            raise RuntimeError("interrupted")
    assert (target / "meta.json").read_text() == "previous"
    assert not (target / "state.parquet").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no temporary folder left behind
    with replace_dir(target, "recording") as tmp:
        (tmp / "state.parquet").write_text("complete")
    assert sorted(p.name for p in target.iterdir()) == [".fieldkit", "state.parquet"]
    assert not any(TMP_MARK in p.name for p in tmp_path.iterdir())


def test_atomic_write_replaces_whole_file_and_refuses_directories(tmp_path):
    f = tmp_path / "a.json"
    atomic_write_text(f, "one")
    atomic_write_text(f, "two")
    assert f.read_text() == "two"
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]
    with pytest.raises(ConfigError, match="is a directory"):
        atomic_write_text(tmp_path, "x")
    with pytest.raises(ConfigError, match="does not exist"):
        atomic_write_text(tmp_path / "missing" / "a.json", "x")


def test_result_json_carries_its_kind(tmp_path):
    write_result(tmp_path, "replay", {"closure_error_m": 0.01, "runs": {"mpc": {"mae_m": float("nan")}}})
    data = read_result(tmp_path)
    assert data["kind"] == "replay" and data["runs"]["mpc"]["mae_m"] is None
    (tmp_path / "result.json").write_text('{"kind": "nonsense"}')
    with pytest.raises(RecordingError, match="kind"):
        read_result(tmp_path)


def test_json_safe_makes_strict_json():
    obj = {"a": (1, 2.5, math.inf), "b": np.float64(np.nan), "c": np.arange(3), "d": np.int64(7)}
    assert json_safe(obj) == {"a": [1, 2.5, None], "b": None, "c": [0, 1, 2], "d": 7}
    assert json.loads(dumps(obj)) == {"a": [1, 2.5, None], "b": None, "c": [0, 1, 2], "d": 7}
    with pytest.raises(TypeError):
        json_safe(object())
