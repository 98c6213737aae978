"""Hostile inputs of the second probe (issue 16, classes 4-6 and 9): every small file fieldkit reads.

One bounded reader (:mod:`fieldkit.inputs`) serves every settings, parameter,
mapping and result file, and one row-count check every parquet table. The
reproducers of the probe, one test each: a FIFO or ``/dev/zero`` as a file
(never blocks: the runs are real subprocesses with a timeout, and a FIFO with
no writer would block a plain ``open`` forever, so the timeout is only the
failure mode, never the measurement); deep nesting, 400-digit integers,
NaN/Infinity, duplicate keys; a parquet file claiming 3e8 rows; settings
without an upper bound; a covariance of 1e300; booleans where numbers belong.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from fieldkit.cli import main
from fieldkit.errors import ConfigError, RecordingError
from fieldkit.inputs import load_json, load_toml, parquet_rows, read_small, refuse_special

ROOT = Path(__file__).resolve().parents[1]
EXCITATION = ROOT / "recordings" / "excitation_run.mcap"
PAPER = ROOT / "recordings" / "paper_run"


def _run(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    """``python -m fieldkit ARGS`` as a subprocess; a hang is a TimeoutExpired (the test fails)."""
    return subprocess.run([sys.executable, "-m", "fieldkit", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout, stdin=subprocess.DEVNULL)


def _one_line_exit_2(res: subprocess.CompletedProcess[str], message: str) -> None:
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2, (res.returncode, res.stderr)
    assert len(lines) == 1 and lines[0].startswith("fieldkit: error: "), res.stderr
    assert message in lines[0], lines[0]


def _cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(argv)
    err = capsys.readouterr().err
    return code, err


def _refused(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    code, err = _cli(argv, capsys)
    lines = err.strip().splitlines()
    assert code == 2, (code, err)
    assert len(lines) == 1 and lines[0].startswith("fieldkit: error: ") and "Traceback" not in err, err
    assert message in lines[0], lines[0]


@pytest.fixture()
def fifo(tmp_path: Path) -> Path:
    path = tmp_path / "fifo"
    os.mkfifo(path)
    return path


# --- class 4: hangs on a FIFO --------------------------------------------------------------------------------

@pytest.mark.parametrize("args", [
    ("simulate", "--duration", "1", "--params", "{fifo}"),
    ("simulate", "--duration", "1", "--controller-config", "{fifo}"),
    ("map", str(EXCITATION), "--out", "{fifo}"),
    ("identify", str(EXCITATION), "--out", "{fifo}"),
], ids=["params", "controller-config", "map-out", "identify-out"])
def test_a_fifo_never_blocks(fifo: Path, args: tuple[str, ...]) -> None:
    res = _run(*[a.format(fifo=fifo) for a in args])
    _one_line_exit_2(res, str(fifo))
    assert "FIFO" in res.stderr
    assert fifo.exists() and not fifo.is_file()  # left as it was


def test_bounded_reader_refuses_what_is_not_a_regular_file(tmp_path: Path, fifo: Path) -> None:
    with pytest.raises(ConfigError, match="is not a regular file"):
        read_small(fifo, "parameter file")
    with pytest.raises(ConfigError, match="/dev/zero is not a regular file"):
        read_small("/dev/zero", "parameter file")
    with pytest.raises(ConfigError, match="is a directory"):
        read_small(tmp_path, "parameter file")
    big = tmp_path / "big.toml"
    big.write_bytes(b"# " + b"x" * 2000 + b"\n")
    with pytest.raises(ConfigError, match="big.toml is 2003 bytes"):
        read_small(big, "parameter file", cap=1000)
    assert read_small(big, "parameter file", cap=2003) == big.read_bytes()


def test_output_checks_refuse_fifos_and_devices(tmp_path: Path, fifo: Path) -> None:
    with pytest.raises(ConfigError, match="it is a FIFO"):
        refuse_special(fifo, "mapping file")
    node = tmp_path / "null"
    try:
        os.mknod(node, 0o600 | 0o020000, os.makedev(1, 3))  # a char device made here, never the system's
    except PermissionError:
        pytest.skip("creating a device node needs root")
    with pytest.raises(ConfigError, match="it is a device"):
        refuse_special(node)
    assert refuse_special(tmp_path / "new.toml") == tmp_path / "new.toml"
    assert refuse_special(tmp_path) == tmp_path


# --- class 5: unbounded memory ----------------------------------------------------------------------------------

def test_dev_zero_as_params_is_refused_at_once(capsys: pytest.CaptureFixture[str]) -> None:
    _refused(["simulate", "--duration", "1", "--params", "/dev/zero"], "/dev/zero is not a regular file", capsys)


def test_a_huge_number_in_result_json_is_refused_by_size(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    import fieldkit.inputs

    folder = tmp_path / "sw"
    folder.mkdir()
    (folder / "result.json").write_text('{"kind": "sweep", "rows": [' + "1" * 5000 + "]}")
    monkeypatch.setattr(fieldkit.inputs, "MAX_SMALL_FILE", 4096)  # the cap, scaled down (real: 32 MiB)
    with pytest.raises(ConfigError, match="only up to"):
        load_json(folder / "result.json", "result file", cap=fieldkit.inputs.MAX_SMALL_FILE)


def _forged_parquet(path: Path, rows: int, columns: tuple[str, ...] = ("t_s",)) -> Path:
    """A small parquet file that truly holds ``rows`` rows of a constant (run-length encoded to nothing)."""
    chunk = 1_000_000
    table = pa.table({c: pa.array(np.zeros(chunk)) for c in columns})
    with pq.ParquetWriter(path, table.schema, compression="zstd") as writer:
        for _ in range(rows // chunk):
            writer.write_table(table, row_group_size=chunk)
    return path


def test_a_parquet_file_claiming_far_more_rows_than_bytes_is_refused_unread(tmp_path: Path) -> None:
    path = _forged_parquet(tmp_path / "aligned.parquet", 20_000_000, ("t_s", "u", "v", "r"))
    size = path.stat().st_size
    assert size < 2_000_000  # 20 million rows in well under 2 MB
    with pytest.raises(RecordingError, match=f"claims 20000000 rows x 4 columns in {size} bytes"):
        parquet_rows(path, "aligned table")
    real = tmp_path / "real.parquet"
    pd.DataFrame({"t_s": np.arange(50_000) * 0.01, "u": np.sin(np.arange(50_000))}).to_parquet(real)
    assert parquet_rows(real) == (50_000, 2)


def test_forged_aligned_and_state_parquet_are_one_line_errors(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    _forged_parquet(tmp_path / "aligned.parquet", 10_000_000, ("t_s", "u", "v", "r", "f1", "f2", "f3", "f4"))
    _refused(["identify", str(tmp_path / "aligned.parquet"), "--out", str(tmp_path / "p.toml")],
             "claims 10000000 rows", capsys)
    imp = tmp_path / "imp"
    imp.mkdir()
    (imp / "audit.json").write_text("{}")
    _forged_parquet(imp / "state.parquet", 10_000_000, ("t_s", "x", "y"))
    _refused(["report", str(imp), "--out", str(tmp_path / "rep")], "claims 10000000 rows", capsys)
    assert not (tmp_path / "p.toml").exists() and not (tmp_path / "rep").exists()


# --- class 6: exit 1 instead of a clear exit 2 -------------------------------------------------------------------

@pytest.mark.parametrize("text, message", [
    ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    ('{"kind": "sweep", "x": ' + "1" * 400 + "}", "400 digits"),
    ('{"kind": "sweep", "x": NaN}', "NaN is not a number JSON allows"),
    ('{"kind": "sweep", "x": 1e999}', "the number at x is inf"),
    ('{"kind": "sweep", "kind": "replay"}', "the key 'kind' appears twice"),
    ('{"kind": "sweep", "rows": [1, {"mae_m": -Infinity}]}', "Infinity is not a number JSON allows"),
])
def test_strict_json(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "result.json"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_json(path, "result file")


@pytest.mark.parametrize("text, message", [
    ("a = " + "[" * 5000 + "]" * 5000, "nested too deeply"),
    ("[vessel]\nm11 = 1" + "0" * 400, "the integer at vessel.m11 has 401 digits"),
    ("[vessel]\nm11 = nan", "the number at vessel.m11 is nan"),
    ("[sysid.covariance]\nmatrix = [[1, 2], [3, inf]]", r"the number at sysid.covariance.matrix\[1\]\[1\] is inf"),
    ("[vessel]\nm11 = 1e999", "is inf"),
])
def test_strict_toml(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "params.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_toml(path, "parameter file")


@pytest.mark.parametrize("name, text, message", [
    ("deep.json", "[" * 100_000, "nested too deeply"),
    ("dup.json", '{"kind": "sweep", "kind": "sweep"}', "appears twice"),
    ("big.json", '{"kind": "sweep", "tasks": ' + "9" * 400 + "}", "400 digits"),
])
def test_hostile_result_json_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, text: str,
                                       message: str) -> None:
    folder = tmp_path / "res"
    folder.mkdir()
    (folder / "result.json").write_text(text)
    _refused(["report", str(folder), "--out", str(tmp_path / "rep")], message, capsys)


def test_hostile_audit_json_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    imp = tmp_path / "imp"
    imp.mkdir()
    pd.DataFrame({"x": [0.0, 1.0]}, index=pd.Index([0.0, 0.1], name="t_s")).to_parquet(imp / "state.parquet")
    (imp / "audit.json").write_text('{"paths": ["a"], "paths": ["b"]}')
    _refused(["report", str(imp), "--out", str(tmp_path / "rep")], "the key 'paths' appears twice", capsys)
    (imp / "audit.json").write_text("[" * 50_000 + "]" * 50_000)
    _refused(["report", str(imp), "--out", str(tmp_path / "rep")], "nested too deeply", capsys)


# --- class 4 (settings) and 9: ranges, booleans, covariances -----------------------------------------------------

def test_warmup_of_a_billion_iterations_is_refused_up_front(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "nmpc.toml"
    cfg.write_text("[nmpc]\nwarmup_iter = 1000000000\n")
    _refused(["simulate", "--duration", "1", "--controller", "mpc", "--controller-config", str(cfg)],
             "warmup_iter must be an integer in [1, 10000], got 1000000000", capsys)


def _params_with_covariance(path: Path, matrix: str, gains: str = "[1.0, 1.0, 1.0, 1.0]") -> Path:
    path.write_text("[vessel]\nm11 = 3.5\nm22 = 3.9\n"
                    f"[sysid]\nthrust_gains = {gains}\n"
                    f"[sysid.covariance]\nnames = [\"m11\", \"m22\"]\nmatrix = {matrix}\n")
    return path


@pytest.mark.parametrize("matrix, message", [
    ("[[1e300, 0.0], [0.0, 0.01]]", "gives m11 a standard deviation of 1e+150, more than 10 times its value 3.5"),
    ("[[1e308, 0.0], [0.0, 1e308]]", "standard deviation of 1e+154"),
    ("[[" + "1" * 400 + ", 0], [0, 1]]", "has 400 digits"),
    ("[[true, 0.0], [0.0, 0.01]]", "true/false are not numbers"),
    ("[[0.01, 0.0], [0.0, \"x\"]]", "matrix must be a square table of finite numbers"),
])
def test_covariances_that_say_nothing_are_refused(tmp_path: Path, matrix: str, message: str) -> None:
    from fieldkit.model.paramfile import load_parameter_file

    with pytest.raises(ConfigError, match=message.replace("+", r"\+").replace("[", r"\[")):
        load_parameter_file(_params_with_covariance(tmp_path / "p.toml", matrix))


def test_a_sane_covariance_still_loads(tmp_path: Path) -> None:
    from fieldkit.model.paramfile import load_parameter_file

    pfile = load_parameter_file(_params_with_covariance(tmp_path / "p.toml", "[[0.04, 0.01], [0.01, 0.09]]"))
    assert pfile.cov_names == ("m11", "m22") and pfile.cov is not None and pfile.cov[1, 1] == 0.09


def test_replay_ensemble_from_a_covariance_of_1e300_is_exit_2(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    params = _params_with_covariance(tmp_path / "p.toml", "[[1e300, 0.0], [0.0, 0.01]]")
    _refused(["replay", str(PAPER), "--params", str(params), "--ensemble", "4", "--out", str(tmp_path / "rp")],
             "more than 10 times its value", capsys)
    assert not (tmp_path / "rp").exists()


@pytest.mark.parametrize("gains", ["[true, 1.0, 1.0, 1.0]", "[1.0, 1.0, 1.0, 1e300]"])
def test_thrust_gains_must_be_numbers_in_range(tmp_path: Path, gains: str) -> None:
    from fieldkit.model.paramfile import load_parameter_file

    with pytest.raises(ConfigError, match="thrust_gains must be four positive numbers up to 100"):
        load_parameter_file(_params_with_covariance(tmp_path / "p.toml", "[[0.04, 0.0], [0.0, 0.09]]", gains))


def test_booleans_are_not_numbers_in_the_library() -> None:
    from fieldkit.io.export import check_export_options
    from fieldkit.sim import get_scenario

    with pytest.raises(ConfigError, match="disturbance scale must be a number"):
        get_scenario("paper", True)
    with pytest.raises(ConfigError, match="rate must be in"):
        check_export_options(True, None)
    with pytest.raises(ConfigError, match="gap must be in"):
        check_export_options(None, True)


def test_strict_json_keeps_what_fieldkit_writes(tmp_path: Path) -> None:
    from fieldkit.jsonutil import dumps

    data = {"kind": "sweep", "rows": [{"mae_m": 0.25, "seed": 2**63 - 1, "error": None, "ok": True}],
            "t0_ns": 1_781_510_400_000_000_000}
    path = tmp_path / "result.json"
    path.write_text(dumps(data))
    assert load_json(path) == json.loads(path.read_text())


@pytest.fixture(scope="module")
def an_import(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("imp") / "imp"
    assert main(["import", str(EXCITATION), "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("key, value", [("paths", [1, "a"]), ("duration_s", "x"), ("topics", "x"),
                                        ("findings", True)])
def test_wrong_typed_audit_fields_are_one_line_exit_2(an_import: Path, tmp_path: Path, key: str, value: Any,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    imp = tmp_path / "imp"
    shutil.copytree(an_import, imp)
    audit = json.loads((imp / "audit.json").read_text())
    audit[key] = value
    (imp / "audit.json").write_text(json.dumps(audit))
    _refused(["report", str(imp), "--out", str(tmp_path / "rep")],
             "a field of its result.json or audit.json has the wrong type or shape", capsys)
    assert not (tmp_path / "rep").exists()


@pytest.mark.parametrize("write, message", [
    (lambda p: p.write_bytes(b"PAR1" + b"\x00garbage" * 10 + b"PAR1"), "is not a readable parquet file"),
    (lambda p: pd.DataFrame({"X": ["a"], "Y": [0.0], "N": [0.0]}).to_parquet(p), "column X must hold numbers"),
    (lambda p: pd.DataFrame({"X": [0.0], "Y": [0.0]}).to_parquet(p), "lacks the column(s) N"),
])
def test_a_garbage_disturbance_table_is_a_recording_error(tmp_path: Path, write: Any, message: str) -> None:
    from fieldkit.inputs import read_parquet
    from fieldkit.report.result_report import DISTURBANCE_COLUMNS

    path = tmp_path / "disturbance.parquet"
    write(path)
    with pytest.raises(RecordingError, match=message.replace("(", r"\(").replace(")", r"\)")):
        read_parquet(path, "disturbance table", DISTURBANCE_COLUMNS, numeric=True)
