"""CLI: ``fieldkit inspect`` and ``fieldkit import`` on written and real recordings, and their one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from bagkit import Msgs, store, write_bag

from fieldkit.cli import main
from fieldkit.control.registry import make_controller
from fieldkit.io import write_recording
from fieldkit.io.writers.bags import FORMATS
from fieldkit.model.frames import wrap_angle
from fieldkit.sim import get_scenario, simulate

REAL = Path(__file__).parent / "data" / "real"
JACKAL = REAL / "robot_localization_jackal_test2.bag"


@pytest.fixture(scope="module")
def run():
    return simulate(make_controller("baseline"), get_scenario("paper"), duration_s=4.0, seed=5)


def cli_json(capsys, *args: str) -> dict:
    code = main(list(args))
    out = capsys.readouterr()
    assert code == 0, out.err
    return json.loads(out.out)


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fieldkit", *args], capture_output=True, text=True)


@pytest.mark.parametrize("fmt", FORMATS)
def test_import_every_written_format(run, tmp_path, capsys, fmt):
    bag = write_recording(run, tmp_path / "run", format=fmt, odom_noise=False)
    summary = cli_json(capsys, "import", str(bag), "--out", str(tmp_path / "out"), "--json")
    assert set(summary) == {"rows", "columns", "duration_s", "findings", "capabilities"}
    assert summary["rows"] == 40 and summary["duration_s"] == pytest.approx(3.9)
    assert summary["columns"][:10] == ["x", "y", "psi", "u", "v", "r", "f1", "f2", "f3", "f4"]
    assert "reference_x" in summary["columns"] and summary["columns"][-1] == "valid"
    out = tmp_path / "out"
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [".fieldkit", "aligned.parquet", "audit.json", "state.parquet", "thrust.parquet", "reference.parquet", "imu.parquet",
         "disturbance.parquet", "controller.parquet"])
    al = pd.read_parquet(out / "aligned.parquet")
    want = run.states()
    err = al[["x", "y", "psi", "u", "v", "r"]].to_numpy() - want
    err[:, 2] = wrap_angle(err[:, 2])
    assert np.abs(err).max() < 1e-6 and al["valid"].all()
    np.testing.assert_allclose(al[["f1", "f2", "f3", "f4"]].to_numpy(), run.thrust.to_numpy(), atol=1e-6)
    imu = pd.read_parquet(out / "imu.parquet")
    np.testing.assert_allclose(imu["wz"].to_numpy(), run.table("imu")["wz"].to_numpy(), atol=1e-12)
    audit = json.loads((out / "audit.json").read_text())
    assert audit["format"] == fmt and audit["mapping"]["odom"]["topic"] == "/vessel/odom"
    assert {t["topic"] for t in audit["topics"]} >= {"/vessel/odom", "/imu/data", "/sim/current"}
    assert audit["findings"] == summary["findings"]


def test_simulate_then_import_cli_chain(tmp_path, capsys):
    sim = cli_json(capsys, "simulate", "--scenario", "calm", "--duration", "3", "--format", "rosbag2-sqlite3",
                   "--out", str(tmp_path / "bag"), "--no-odom-noise", "--json")
    summary = cli_json(capsys, "import", sim["path"], "--out", str(tmp_path / "o"), "--rate", "20", "--json")
    assert summary["rows"] == 59  # 2.9 s at 20 Hz, both ends included
    rec = simulate(make_controller("baseline"), get_scenario("calm"), duration_s=3.0, seed=0)
    al = pd.read_parquet(tmp_path / "o" / "aligned.parquet")
    np.testing.assert_allclose(al["x"].to_numpy()[::2], rec.state["x"].to_numpy(), atol=1e-6)
    # re-importing into the same directory replaces the previous outputs
    assert cli_json(capsys, "import", sim["path"], "--out", str(tmp_path / "o"), "--json")["rows"] == 30


def test_import_jackal_with_flags(tmp_path, capsys):
    summary = cli_json(capsys, "import", str(JACKAL), "--out", str(tmp_path / "j"),
                       "--odom", "/jackal_velocity_controller/odom", "--imu", "/imu/data", "--json")
    assert summary["rows"] == 3060 and summary["duration_s"] == pytest.approx(61.18, abs=0.01)
    assert summary["columns"] == ["x", "y", "psi", "u", "v", "r", "valid"]
    rates = [f for f in summary["findings"] if f["kind"] == "rate"]
    assert len(rates) == 2 and all("50.000 Hz" in f["detail"] for f in rates)
    audit = json.loads((tmp_path / "j" / "audit.json").read_text())
    assert audit["mapping"]["odom"]["guessed"] is False
    assert len(pd.read_parquet(tmp_path / "j" / "state.parquet")) == 3060


def test_import_with_ned_mapping_file(tmp_path, capsys):
    ts = store(False)
    mk = Msgs(ts, False)
    t = np.arange(20) * 0.1
    stamps = 1_781_510_400 * 10**9 + np.rint(t * 1e9).astype(np.int64)
    msgs = [(int(s), mk.odometry(int(s), 1.0 + k, 2.0, 0.5, 0.3, 0.1, -0.2)) for k, s in enumerate(stamps)]
    bag = write_bag(tmp_path / "ned", ts, [("/boat/nav", "nav_msgs/msg/Odometry", msgs)], False)
    mapping = tmp_path / "boat.toml"
    mapping.write_text('frame = "ned"\n\n[odom]\ntopic = "/boat/nav"\nvelocity = "twist"\n')  # keep the twist, at odds with the pose
    cli_json(capsys, "import", str(bag), "--out", str(tmp_path / "o"), "--mapping", str(mapping), "--json")
    al = pd.read_parquet(tmp_path / "o" / "aligned.parquet")
    np.testing.assert_allclose(al[["y", "psi", "u", "v", "r"]].iloc[0], [2.0, 0.5, 0.3, 0.1, -0.2], atol=1e-12)
    np.testing.assert_allclose(al["x"], 1.0 + np.arange(20), atol=1e-12)


def test_inspect_json_real_fixtures(capsys):
    rep = cli_json(capsys, "inspect", str(JACKAL), "--json")
    assert set(rep) >= {"format", "duration_s", "message_count", "topics", "findings"}
    assert {t["name"]: (t["type"], t["count"], round(t["rate_hz"], 3)) for t in rep["topics"]} == {
        "/jackal_velocity_controller/odom": ("nav_msgs/msg/Odometry", 3060, 50.0),
        "/imu/data": ("sensor_msgs/msg/Imu", 3061, 50.0)}
    for talker in ("rosbag2_talker_mcap", "rosbag2_talker_sqlite3"):
        rep = cli_json(capsys, "inspect", str(REAL / talker), "--json")
        assert rep["message_count"] == 20 and rep["duration_s"] == pytest.approx(4.531, abs=1e-3)
        assert {t["name"]: t["count"] for t in rep["topics"]} == {"/topic": 10, "/rosout": 10, "/parameter_events": 0}
        assert set(rep["topics"][0]) == {"name", "type", "count", "rate_hz"}
        empty = [f for f in rep["findings"] if f["kind"] == "empty-topic"]
        assert [f["topic"] for f in empty] == ["/parameter_events"]
        assert set(empty[0]) == {"severity", "kind", "topic", "detail"}


def test_inspect_human_output(capsys):
    assert main(["inspect", str(REAL / "rosbag2_talker_mcap")]) == 0
    out = capsys.readouterr().out
    assert "20 messages" in out and "/parameter_events" in out and "empty-topic" in out


def _bad_inputs(tmp_path: Path) -> list[tuple[Path, str]]:
    (tmp_path / "notabag").mkdir()
    (tmp_path / "notabag" / "notes.txt").write_text("field notes")
    (tmp_path / "empty.bag").write_bytes(b"")
    (tmp_path / "text.mcap").write_text("this is not an mcap file\n")
    return [(tmp_path / "notabag", "is a directory but not a recording"), (tmp_path / "empty.bag", "is empty"),
            (tmp_path / "text.mcap", "is not an MCAP file")]


@pytest.mark.parametrize("command", ["inspect", "import"])
def test_bad_inputs_are_one_line_errors(tmp_path, command):
    for path, message in _bad_inputs(tmp_path):
        args = [command, str(path)] + (["--out", str(tmp_path / "out")] if command == "import" else [])
        res = run_cli(*args)
        assert res.returncode == 2, res.stderr
        assert "Traceback" not in res.stderr
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("fieldkit: error: ") and message in lines[0], lines


def test_import_errors(tmp_path, capsys):
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "thesis.pdf").write_text("x")
    cases = [
        (["import", str(JACKAL), "--out", str(tmp_path / "busy")], "is not an import folder written by fieldkit"),
        (["import", str(JACKAL), "--out", str(tmp_path / "o"), "--mapping", str(tmp_path / "none.toml")],
         "does not exist"),
        (["import", str(JACKAL), "--out", str(tmp_path / "o"), "--odom", "/nope"], "not in the recording"),
        (["import", str(JACKAL), "--out", str(tmp_path / "o"), "--rate", "0"], "--rate must be in (0, 10000] Hz"),
        (["import", str(REAL / "rosbag2_talker_mcap"), "--out", str(tmp_path / "t")], "no state could be built"),
    ]
    for args, message in cases:
        assert main(args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err[-1].startswith("fieldkit: error: ") and message in err[-1], err
    assert (tmp_path / "t" / "audit.json").is_file()  # partial results are kept


# -- every real fixture, intact and damaged: documented JSON or one line, never a traceback ------------

_INSPECT_KEYS = {"format", "paths", "duration_s", "message_count", "topics", "findings", "capabilities"}
_IMPORT_KEYS = {"rows", "columns", "duration_s", "findings", "capabilities"}


def _check_findings(findings: list) -> None:
    for f in findings:
        assert set(f) == {"severity", "kind", "topic", "detail"} and f["severity"] in ("info", "warning", "error")
        assert isinstance(f["kind"], str) and isinstance(f["detail"], str) and "\n" not in f["detail"]
        assert f["topic"] is None or isinstance(f["topic"], str)


def _damaged_copy(src: Path, dst: Path, variant: str, rng: np.random.Generator) -> Path:
    import shutil

    if src.is_dir():
        shutil.copytree(src, dst)
        storage = next(p for p in sorted(dst.iterdir()) if p.suffix in (".mcap", ".db3"))
    else:
        dst = dst.with_name(dst.name + src.suffix)
        shutil.copyfile(src, dst)
        storage = dst
    data = bytearray(storage.read_bytes())
    if variant.startswith("cut"):
        data = data[:int(len(data) * float(variant[3:]))]
    elif variant == "flip":
        for at in rng.integers(0, len(data), 8):
            data[int(at)] ^= 0xFF
    elif variant == "zero":
        at = int(rng.integers(len(data)))
        data[at:at + 512] = bytes(len(data[at:at + 512]))
    storage.write_bytes(bytes(data))
    return dst


@pytest.mark.parametrize("fixture", ["robot_localization_jackal_test2.bag", "rosbag2_talker_mcap",
                                     "rosbag2_talker_sqlite3", "rosbag2_talker_mcap/talker.mcap",
                                     "rosbag2_talker_sqlite3/talker.db3"])
def test_cli_on_intact_and_damaged_real_fixtures(tmp_path, capsys, fixture):
    rng = np.random.default_rng(len(fixture))
    for variant in ("intact", "cut0.3", "cut0.99", "cut0.9999", "flip", "zero"):
        path = _damaged_copy(REAL / fixture, tmp_path / f"{variant}_{Path(fixture).stem}", variant, rng)
        for command in ("inspect", "import"):
            out = tmp_path / f"out_{variant}"
            args = [command, str(path), "--json"] + (["--out", str(out)] if command == "import" else [])
            code = main(args)  # any exception other than a FieldkitError would escape here
            res = capsys.readouterr()
            if code == 0:
                doc = json.loads(res.out)
                assert set(doc) == (_INSPECT_KEYS if command == "inspect" else _IMPORT_KEYS), (variant, doc.keys())
                _check_findings(doc["findings"])
                if command == "inspect":
                    assert isinstance(doc["message_count"], int) and doc["duration_s"] >= 0
                    for t in doc["topics"]:
                        assert set(t) == {"name", "type", "count", "rate_hz"} and t["count"] >= 0
                    if variant == "intact":
                        assert not [f for f in doc["findings"] if f["kind"] in ("truncated", "corrupt_chunk")]
                    elif variant.startswith("cut"):  # a cut file always says so
                        assert any(f["kind"] == "truncated" for f in doc["findings"]), (fixture, variant)
                else:
                    assert doc["rows"] > 0 and doc["columns"][-1] == "valid"
                    assert (out / "audit.json").is_file() and (out / "aligned.parquet").is_file()
            else:
                lines = res.err.strip().splitlines()
                assert code == 2 and lines and lines[-1].startswith("fieldkit: error: "), (variant, res.err)
                assert "Traceback" not in res.err
            if variant == "intact":
                expect_ok = command == "inspect" or fixture.startswith("robot")
                assert (code == 0) == expect_ok, (command, res.err)


# -- the hand-read `import` command line (issue 20: the command starts without typer) ---------------------------

def _typer_import_command():
    import typer

    from fieldkit.cli import app

    return typer.main.get_command(app).commands["import"]


def test_the_hand_read_import_flags_are_the_commands_flags():
    from fieldkit.cli.import_run import IMPORT_OPTIONS, IMPORT_SWITCHES

    cmd = _typer_import_command()
    options = {o for p in cmd.params if p.param_type_name == "option" and not p.is_flag for o in p.opts}
    switches = {o for p in cmd.params if p.param_type_name == "option" and p.is_flag for o in p.opts}
    assert options == set(IMPORT_OPTIONS) and switches == set(IMPORT_SWITCHES)
    assert [p.name for p in cmd.params if p.param_type_name == "argument"] == ["paths"]


@pytest.mark.parametrize("line", [
    ["a.bag", "--out", "o"],
    ["a.bag", "b.bag", "--out=o", "--rate", "10", "--max-gap", "0.5", "--json"],
    ["--odom", "/x", "d", "--out", "o", "--mapping", "m.toml", "--thrust=/t", "--rate", "1e2"],
    ["a", "--imu", "/imu", "--reference", "/ref", "--pose", "/p", "--twist", "/tw", "--out", "o", "--max-gap", ".25"],
])
def test_the_hand_read_line_gives_what_typer_gives(line):
    from fieldkit.cli.import_run import IMPORT_ROLES, parse_import

    fast = parse_import(["import", *line])
    assert fast is not None and parse_import(["--debug", "import", *line]) == fast
    params = dict(_typer_import_command().make_context("import", list(line)).params)
    params["paths"] = list(params["paths"])
    params["roles"] = {r: params.pop(r) for r in IMPORT_ROLES}
    assert fast == params


@pytest.mark.parametrize("line", [
    ["import", "a", "--out", "o", "--rate", "inf"], ["import", "a", "--out", "o", "--rate", "-1"],
    ["import", "a", "--out", "o", "--rate", "1_0"], ["import", "--help"], ["import", "a"], ["import", "--out", "o"],
    ["import", "a", "--out", "o", "--out", "p"], ["import", "a", "--out", "o", "-x"], ["import", "a", "--out"],
    ["import", "a", "--out", "o", "--"], ["import", "a", "--out", "--json"], ["import", "a", "--out", ""],
    ["import", "a", "--out", "o", "--json=1"], ["inspect", "a"], [], ["--version"],
])
def test_a_line_the_hand_reader_does_not_know_goes_to_typer(line):
    from fieldkit.cli.import_run import parse_import

    assert parse_import(line) is None


def test_the_packages_app_is_the_typer_application_whatever_was_imported_first():
    """``fieldkit.cli`` loads its commands on first use; a command module imported first must not leave the
    submodule ``fieldkit.cli.app`` where ``from fieldkit.cli import app`` looks (the application is callable)."""
    code = ("import sys, fieldkit.cli.cmd_sweep; from fieldkit.cli import app; import fieldkit.cli as c; "
            "print(type(app).__name__, type(c.app).__name__, 'typer' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["Typer", "Typer", "True"]
    lazy = subprocess.run([sys.executable, "-c", "import sys, fieldkit.cli; print('typer' in sys.modules)"],
                          capture_output=True, text=True, check=True).stdout.split()
    assert lazy == ["False"]  # importing the package (for main) loads no command and no typer


def test_import_pauses_the_garbage_collector_only_while_it_runs(tmp_path, capsys):
    """run_import pauses the cyclic GC for its imports and tables, and gives it back, after success or error."""
    import gc

    from fieldkit.cli import main

    root = Path(__file__).resolve().parents[1]
    assert gc.isenabled()
    assert main(["import", str(root / "recordings" / "excitation_run.mcap"), "--out", str(tmp_path / "ok")]) == 0
    assert gc.isenabled() and (tmp_path / "ok" / "aligned.parquet").is_file()
    assert main(["import", str(tmp_path / "missing.mcap"), "--out", str(tmp_path / "bad")]) == 2
    assert gc.isenabled() and "missing.mcap" in capsys.readouterr().err
    gc.disable()
    try:
        assert main(["import", str(root / "recordings" / "excitation_run.mcap"), "--out", str(tmp_path / "ok")]) == 0
        assert not gc.isenabled()  # a caller's own pause is kept
    finally:
        gc.enable()
