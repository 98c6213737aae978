"""A sweep trusts no stored input (issue 16, classes 5, 6, 8 and 9).

A resumed sweep reads its task files instead of running the tasks again. Each
reproducer of the probe tampers with one task file of a finished sweep, reruns
the sweep, and checks that the result holds the very rows of the untouched
sweep (the tampered task was run again), that the rejected file is named with
its reason, and that no control character reaches the terminal. Grids too
large to build and a ``tasks/`` link out of ``--out`` are refused up front.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from fieldkit.cli import main
from fieldkit.errors import ConfigError
from fieldkit.study.sweep import SweepSpec, parse_scales, parse_seeds, run_sweep

SPEC = SweepSpec(scales=(1.0, 2.0), seeds=(0,), controllers=("mpc", "mpc-cbf"), duration_s=2.0)
FILE = "mpc_scale1_seed0.parquet"


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("sweep") / "sw"
    return out, run_sweep(SPEC, out)


def _copy(finished: tuple[Path, dict[str, Any]], tmp_path: Path) -> Path:
    out = tmp_path / "sw"
    shutil.copytree(finished[0], out)
    return out


def _tamper(path: Path, **changes: Any) -> None:
    df = pd.read_parquet(path)
    for key, value in changes.items():
        if value is _DROP:
            df = df.drop(columns=[key])
        else:
            df[key] = pd.Series([value], dtype=object if isinstance(value, str) else None)
    df.to_parquet(path)


_DROP = object()
ESC_NAME = "mpc\x1b[2J\x07\u202e"


@pytest.mark.parametrize("changes, reason", [
    ({"mae_m": 0.0}, "its MAE 0.0 m is not a positive finite number"),
    ({"mae_m": -0.5}, "its MAE -0.5 m is not a positive"),
    ({"mae_m": math.nan}, "its MAE nan m is not a positive"),
    ({"effort_n": math.inf}, "its effort inf N is not a positive"),
    ({"mae_m": "0.1"}, "its mae_m is '0.1', not a number"),
    ({"steps": True}, "its steps is True, not a number"),
    ({"relaxed_steps": 999}, "its step counts (999 relaxed of 20) are inconsistent"),
    ({"effort_n": _DROP}, "it lacks the column(s) effort_n"),
    ({"controller": "mpc-cbf"}, "its controller is 'mpc-cbf', not 'mpc'"),
    ({"controller": ESC_NAME}, "its controller is"),
    ({"scale": 2.0}, "its scale is 2.0, not 1"),
    ({"seed": 7}, "its seed is 7, not 0"),
    ({"error": "diverged"}, "it records an error and metrics at once"),
])
def test_a_tampered_task_file_is_rerun_not_trusted(finished: tuple[Path, dict[str, Any]], tmp_path: Path,
                                                   changes: dict[str, Any], reason: str) -> None:
    out = _copy(finished, tmp_path)
    _tamper(out / "tasks" / FILE, **changes)
    result = run_sweep(SPEC, out)
    assert result["rows"] == finished[1]["rows"]  # the tampered row was computed again
    assert result["resumed"] == 3
    [bad] = result["rejected_task_files"]
    assert bad["task_id"] == "mpc_scale1_seed0" and reason in bad["reason"], bad
    assert _row_of(out / "tasks" / FILE) == _row_of(finished[0] / "tasks" / FILE)  # the file is repaired


def _row_of(path: Path) -> dict[str, Any]:
    return pd.read_parquet(path).iloc[0].to_dict()


def test_other_rejected_files(finished: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    out = _copy(finished, tmp_path)
    path = out / "tasks" / FILE
    df = pd.read_parquet(path)
    pd.concat([df, df]).to_parquet(path)  # two rows
    (out / "tasks" / "mpc-cbf_scale2_seed0.parquet").write_bytes(b"PAR1 garbage PAR1")
    result = run_sweep(SPEC, out)
    assert result["rows"] == finished[1]["rows"]
    reasons = {b["task_id"]: b["reason"] for b in result["rejected_task_files"]}
    assert reasons["mpc_scale1_seed0"] == "it holds 2 rows instead of one"
    assert "parquet" in reasons["mpc-cbf_scale2_seed0"]


def test_a_task_file_claiming_3e8_rows_is_refused_unread(finished: tuple[Path, dict[str, Any]],
                                                         tmp_path: Path) -> None:
    out = _copy(finished, tmp_path)
    path = out / "tasks" / FILE
    chunk = pa.table({"mae_m": pa.array(np.zeros(1_000_000))})
    with pq.ParquetWriter(path, chunk.schema, compression="zstd") as writer:
        for _ in range(30):
            writer.write_table(chunk, row_group_size=1_000_000)
    assert path.stat().st_size < 1_000_000
    result = run_sweep(SPEC, out)
    assert result["rows"] == finished[1]["rows"]
    [bad] = result["rejected_task_files"]
    assert "claims 30000000 rows" in bad["reason"]


def test_the_terminal_never_sees_a_controller_name_from_a_task_file(finished: tuple[Path, dict[str, Any]],
                                                                    tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    out = _copy(finished, tmp_path)
    _tamper(out / "tasks" / FILE, controller=ESC_NAME)
    code = main(["sweep", "--out", str(out), "--scales", "1,2", "--controllers", "mpc,mpc-cbf", "--duration", "2",
                 "--workers", "1"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "warning: reran mpc_scale1_seed0: its stored task file was unusable" in captured.err
    for ch in "\x1b\x07\r\u202e":
        assert ch not in captured.out and ch not in captured.err


def test_format_summary_escapes_controller_names() -> None:
    from fieldkit.study.sweep_summary import format_summary, summarize

    rows = [{"scale": 1.0, "seed": 0, "controller": ESC_NAME, "mae_m": 0.1, "effort_n": 10.0, "relaxed_steps": 0,
             "steps": 20, "error": None}]
    text = format_summary({"summary": summarize(rows), "scales": [1.0], "seeds": [0], "controllers": [ESC_NAME],
                           "scenario": "paper", "duration_s": 2.0, "tasks": 1, "resumed": 1})
    assert "mpc\\x1b[2J\\x07\\u202e" in text and "\x1b" not in text and "\u202e" not in text


def test_a_tasks_link_out_of_the_sweep_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    out = tmp_path / "sw"
    out.mkdir()
    (out / "tasks").symlink_to(elsewhere)
    code = main(["sweep", "--out", str(out), "--scales", "1", "--controllers", "mpc", "--duration", "2",
                 "--workers", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "is a symbolic link" in err[0], err
    assert list(elsewhere.iterdir()) == [] and sorted(p.name for p in out.iterdir()) == ["tasks"]


@pytest.mark.parametrize("argv, message", [
    (["--scales", "0:100:100000000"], "asks for 100000000 scales; a sweep has at most 10000"),
    (["--seeds", "100000000"], "100000000 seeds asked for; a sweep has at most 10000"),
    (["--scales", "0:2:5000", "--seeds", "5000"], "= 100000000 tasks; at most 100000 are allowed"),
    (["--seeds", "1," + "9" * 30], "a seed must be an integer in [0, 9223372036854775807]"),
])
def test_huge_grids_are_refused_before_they_are_built(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                      argv: list[str], message: str) -> None:
    code = main(["sweep", "--out", str(tmp_path / "sw"), *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and message in err[0], err
    assert not (tmp_path / "sw").exists()


def test_grid_limits_in_the_library() -> None:
    assert len(parse_scales("0:1:10000")) == 10_000 and len(parse_seeds(10_000)) == 10_000
    with pytest.raises(ConfigError, match="at most 10000"):
        parse_scales("0:1:10001")
    with pytest.raises(ConfigError, match="at most 10000"):
        parse_seeds("10001")
