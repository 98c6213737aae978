"""The CLI error table (issue 12 item 4): every command, every way a user can get it wrong.

Each row is a command line built from a few prepared files and the message
the user must see. The property checked for every row: exit code 2, exactly
one line on stderr starting ``fieldkit: error:`` that holds the message,
no traceback, not an "internal error", and nothing written where the
command was told to write. Adding a command (``sweep``, ``reproduce``) is
one row per case. Most rows run in-process through :func:`fieldkit.cli.main`;
a few run as real subprocesses, and ``--debug`` is checked to show the
traceback.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fieldkit.atomic.temporaries import TMP_MARK
from fieldkit.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "recordings" / "paper_run"
EXCITATION = ROOT / "recordings" / "excitation_run.mcap"


def _files(base: Path) -> dict[str, str]:
    """The prepared inputs the table refers to as ``{name}``."""
    f = {"paper": str(PAPER), "excitation": str(EXCITATION), "tmp": str(base)}

    def put(name: str, text: str) -> None:
        (base / name).write_text(text)
        f[name.replace(".", "_")] = str(base / name)

    put("notes.txt", "not a recording, not TOML: someone's notes\n")
    put("bad.toml", "[vessel\nm11 =")
    put("tiny.toml", "[vessel]\nm11 = 1e-300\n")
    put("strmass.toml", "[vessel]\nm11 = \"heavy\"\n")
    put("unknown.toml", "[vessel]\nmass = 3.0\n")
    put("bigint.toml", f"[vessel]\nm11 = 1{'0' * 400}\n")
    put("cc_table.toml", "[pid]\nkp = 1.0\n")
    put("cc_type.toml", "[nmpc]\nhorizon = \"long\"\n")
    put("cc_key.toml", "[nmpc]\nhorizont = 20\n")
    put("map_type.toml", "[odom]\ntopic = 3\n")
    put("map_key.toml", "[odom]\ntopic = \"/vessel/odom\"\ncolour = \"red\"\n")
    (base / "foreign").mkdir()
    (base / "foreign" / "thesis.tex").write_text("\\documentclass{article}\n")
    f["foreign"] = str(base / "foreign")
    (base / "adir").mkdir()
    f["adir"] = str(base / "adir")
    aligned = pd.DataFrame({"u": np.linspace(0, 1, 600), "v": np.zeros(600), "r": np.zeros(600),
                            **{c: np.zeros(600) for c in ("f1", "f2", "f3", "f4")}},
                           index=pd.Index(np.arange(600) * 0.1, name="t_s"))
    aligned.to_parquet(base / "zero_thrust.parquet")
    f["zero_thrust"] = str(base / "zero_thrust.parquet")
    return f


# (id, command line with {placeholders}, what the one line must say)
CASES: list[tuple[str, str, str]] = [
    # --- inspect
    ("inspect-missing", "inspect {tmp}/nope.mcap", "nope.mcap"),
    ("inspect-not-a-bag", "inspect {notes_txt}", "notes.txt"),
    ("inspect-bad-option", "inspect {excitation} --colour", "No such option: --colour"),
    ("inspect-no-path", "inspect --json", "Missing argument"),
    # --- import
    ("import-missing", "import {tmp}/nope.mcap --out {tmp}/imp", "nope.mcap"),
    ("import-out-is-file", "import {excitation} --out {notes_txt}", "it is a file"),
    ("import-out-no-parent", "import {excitation} --out {tmp}/no/such/imp", "does not exist"),
    ("import-out-is-input", "import {excitation} --out {excitation}", "one of the inputs"),
    ("import-out-in-input", "import {paper} --out {paper}/imp", "inside the input folder"),
    ("import-out-foreign", "import {excitation} --out {foreign}", "is not an import folder written by fieldkit"),
    ("import-out-unwritable", "import {excitation} --out /proc/self/fieldkit-imp", "cannot write"),
    ("import-rate-huge", "import {excitation} --out {tmp}/imp --rate 1e300", "--rate must be in (0, 10000] Hz"),
    ("import-rate-zero", "import {excitation} --out {tmp}/imp --rate 0", "--rate must be in (0, 10000] Hz"),
    ("import-rate-nan", "import {excitation} --out {tmp}/imp --rate nan", "--rate must be in"),
    ("import-rate-text", "import {excitation} --out {tmp}/imp --rate fast", "Invalid value for '--rate'"),
    ("import-gap-negative", "import {excitation} --out {tmp}/imp --max-gap -1", "--max-gap must be in"),
    ("import-mapping-missing", "import {excitation} --out {tmp}/imp --mapping {tmp}/nope.toml", "does not exist"),
    ("import-mapping-not-toml", "import {excitation} --out {tmp}/imp --mapping {bad_toml}", "not valid TOML"),
    ("import-mapping-dir", "import {excitation} --out {tmp}/imp --mapping {adir}", "mapping file"),
    ("import-mapping-type", "import {excitation} --out {tmp}/imp --mapping {map_type_toml}", "topic"),
    ("import-mapping-key", "import {excitation} --out {tmp}/imp --mapping {map_key_toml}", "colour"),
    ("import-odom-absent", "import {excitation} --out {tmp}/imp --odom /nowhere", "/nowhere"),
    # --- map
    ("map-missing", "map {tmp}/nope.mcap", "nope.mcap"),
    ("map-out-is-input", "map {excitation} --out {excitation}", "one of the inputs"),
    ("map-out-foreign-file", "map {excitation} --out {notes_txt}", "not a mapping file"),
    ("map-out-dir", "map {excitation} --out {adir}", "directory"),
    # --- identify
    ("identify-missing", "identify {tmp}/nope.mcap --out {tmp}/p.toml", "nope.mcap"),
    ("identify-out-is-input", "identify {excitation} --out {excitation}", "one of the inputs"),
    ("identify-out-foreign-file", "identify {excitation} --out {notes_txt}", "not a parameter file"),
    ("identify-out-is-params", "identify {excitation} --out {tiny_toml} --params {tiny_toml}", "one of the inputs"),
    ("identify-params-tiny-mass", "identify {excitation} --out {tmp}/p.toml --params {tiny_toml}",
     "m11 = 1e-300 kg is outside the physical range"),
    ("identify-params-type", "identify {excitation} --out {tmp}/p.toml --params {strmass_toml}", "m11 must be"),
    ("identify-params-key", "identify {excitation} --out {tmp}/p.toml --params {unknown_toml}", "unknown key(s) mass"),
    ("identify-params-bigint", "identify {excitation} --out {tmp}/p.toml --params {bigint_toml}", "the integer at vessel.m11 has 401 digits"),
    ("identify-loss", "identify {excitation} --out {tmp}/p.toml --loss quadratic", "unknown loss 'quadratic'"),
    ("identify-zero-thrust", "identify {zero_thrust} --out {tmp}/p.toml", "thrust commands never change"),
    # --- simulate
    ("simulate-duration-short", "simulate --duration 0.05", "--duration must be in [0.1, 86400] s"),
    ("simulate-duration-year", "simulate --duration 1e9", "--duration must be in [0.1, 86400] s"),
    ("simulate-duration-zero", "simulate --duration 0", "--duration must be in"),
    ("simulate-scale-nan", "simulate --disturbance-scale nan", "--disturbance-scale must be in [0, 100]"),
    ("simulate-scale-negative", "simulate --disturbance-scale -1", "--disturbance-scale must be in"),
    ("simulate-scale-inf", "simulate --disturbance-scale inf", "--disturbance-scale must be in"),
    ("simulate-seed-negative", "simulate --seed -1", "--seed must be in [0, 9223372036854775807]"),
    ("simulate-controller", "simulate --controller pid --duration 1", "unknown controller 'pid'"),
    ("simulate-scenario", "simulate --scenario ocean", "unknown scenario 'ocean'"),
    ("simulate-format", "simulate --format hdf5 --out {tmp}/run", "unknown format 'hdf5'"),
    ("simulate-solver", "simulate --controller mpc --solver magic --duration 1", "unknown NMPC solver 'magic'"),
    ("simulate-out-exists", "simulate --format mcap --out {notes_txt}", "writes a .mcap file"),
    ("simulate-out-foreign", "simulate --out {foreign}", "non-empty directory"),
    ("simulate-out-unwritable", "simulate --out /proc/self/fieldkit-run", "cannot write"),
    ("simulate-params-tiny", "simulate --params {tiny_toml}", "outside the physical range"),
    ("simulate-params-missing", "simulate --params {tmp}/nope.toml", "does not exist"),
    ("simulate-config-table", "simulate --controller mpc --controller-config {cc_table_toml}", "unknown table(s) pid"),
    ("simulate-config-type", "simulate --controller mpc --controller-config {cc_type_toml}", "horizon must be"),
    ("simulate-config-key", "simulate --controller mpc --controller-config {cc_key_toml}", "unknown key(s) horizont"),
    ("simulate-config-baseline", "simulate --controller-config {cc_key_toml}", "apply to the NMPC controllers"),
    # --- replay
    ("replay-missing", "replay {tmp}/nope --out {tmp}/rp", "nope"),
    ("replay-ensemble-zero", "replay {paper} --ensemble 0 --out {tmp}/rp", "--ensemble must be in [1, 10000]"),
    ("replay-seed-negative", "replay {paper} --seed -1 --out {tmp}/rp", "--seed must be in"),
    ("replay-t-start-nan", "replay {paper} --t-start nan --out {tmp}/rp", "--t-start must be in"),
    ("replay-controller", "replay {paper} --controllers mpc,pid --out {tmp}/rp", "unknown controller 'pid'"),
    ("replay-mode", "replay {paper} --mode sideways --out {tmp}/rp", "unknown replay mode 'sideways'"),
    ("replay-out-is-input", "replay {paper} --out {paper}", "one of the inputs"),
    ("replay-out-file", "replay {paper} --out {notes_txt}", "it is a file"),
    ("replay-out-foreign", "replay {paper} --out {foreign}", "not a replay result"),
    ("replay-params-tiny", "replay {paper} --params {tiny_toml} --out {tmp}/rp", "outside the physical range"),
    ("replay-config-table", "replay {paper} --controller-config {cc_table_toml} --out {tmp}/rp", "unknown table"),
    # --- report
    ("report-missing", "report {tmp}/nope --out {tmp}/rep", "nope"),
    ("report-not-a-result", "report {foreign} --out {tmp}/rep", "foreign"),
    ("report-out-is-input", "report {paper} --out {paper}", "one of the inputs"),
    ("report-rrd-in-out", "report {paper} --out {tmp}/rep --rrd {tmp}/rep/runs.rrd", "inside --out"),
    # --- view
    ("view-missing", "view {tmp}/nope.rrd --no-spawn", "does not exist"),
    ("view-not-rrd", "view {notes_txt} --no-spawn", "not a Rerun recording"),
    # --- catalog, campaign
    ("catalog-add-missing", "catalog add {tmp}/nope.mcap --catalog {tmp}/c.duckdb", "nope.mcap"),
    ("catalog-list-none", "catalog list --catalog {tmp}/none.duckdb", "no catalog at"),
    ("catalog-list-not-a-catalog", "catalog list --catalog {notes_txt}", "cannot open the catalog"),
    ("catalog-query-not-sql", "catalog query DROP --catalog {tmp}/none.duckdb", "not valid SQL"),
    ("campaign-none", "campaign {tmp}/none.duckdb --out {tmp}/rep", "no catalog at"),
    ("campaign-bad-pair", "campaign {tmp}/none.duckdb --compare mpc --out {tmp}/rep", "two different controllers"),
    ("campaign-where-not-sql", "campaign {tmp}/none.duckdb --out {tmp}/rep --where 1);DROP(1", "not valid SQL"),
    # --- demo
    ("demo-out-foreign", "demo --out {foreign}", "is not a demo folder written by fieldkit"),
    ("demo-out-file", "demo --out {notes_txt}", "file"),
    ("demo-recordings-missing", "demo --out {tmp}/demo --recordings {tmp}/nope", "needs the bundled recording"),
    ("compile-recordings-missing", "compile --recordings {tmp}/nope", "needs the bundled recording"),
    ("compile-workers", "compile --workers 0", "--workers must be in [1, 64], got 0"),
    # --- sweep
    ("sweep-empty-range", "sweep --scales 0.7:2.5:0 --out {tmp}/sw", "is empty"),
    ("sweep-bad-range", "sweep --scales 0.7:2.5 --out {tmp}/sw", "must be start:stop:count"),
    ("sweep-negative-scale", "sweep --scales=-1,2 --out {tmp}/sw", "finite numbers >= 0"),
    ("sweep-controller", "sweep --controllers mpc,pid --out {tmp}/sw", "unknown controller 'pid'"),
    ("sweep-duration", "sweep --duration 1e9 --out {tmp}/sw", "--duration must be in [0.1, 86400] s"),
    ("sweep-workers", "sweep --workers 0 --out {tmp}/sw", "--workers must be at least 1"),
    ("sweep-scheduler", "sweep --scheduler tcp://127.0.0.1:1 --out {tmp}/sw", "127.0.0.1:1"),
    ("sweep-scheduler-bad", "sweep --scheduler http://x --out {tmp}/sw", "http://x"),
    ("sweep-out-file", "sweep --out {notes_txt}", "it is a file"),
    ("sweep-out-foreign", "sweep --out {foreign}", "not a sweep"),
    ("sweep-params-tiny", "sweep --params {tiny_toml} --out {tmp}/sw", "outside the physical range"),
    # --- reproduce
    ("reproduce-out-file", "reproduce --out {notes_txt}", "notes.txt"),
    ("reproduce-workers", "reproduce --workers 0 --out {tmp}/rp", "--workers must be at least 1"),
    # --- root
    ("root-unknown-command", "fly", "No such command 'fly'"),
    ("root-bad-option", "--verbose inspect {excitation}", "No such option: --verbose"),
]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, str]:
    return _files(tmp_path_factory.mktemp("cli-errors"))


def _argv(line: str, files: dict[str, str]) -> list[str]:
    return [part.format(**files) for part in line.split()]


def _listing(base: Path) -> list[str]:
    return sorted(str(p.relative_to(base)) for p in base.rglob("*"))


@pytest.mark.parametrize("line,message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_cli_error_table(line, message, files, capsys):
    base = Path(files["tmp"])
    before = _listing(base)
    code = main(_argv(line, files))
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2, (code, out, err)
    assert len(lines) == 1 and lines[0].startswith("fieldkit: error: "), err
    assert message in lines[0], lines[0]
    assert "Traceback" not in err and "internal error" not in err
    assert _listing(base) == before  # nothing written, no temporary left


def test_every_command_is_in_the_table():
    from fieldkit.cli.app import app

    commands = {c.name or c.callback.__name__ for c in app.registered_commands}
    covered = {line.split()[0] for _, line, _ in CASES}
    assert commands <= covered, f"commands without error rows: {sorted(commands - covered)}"


@pytest.mark.parametrize("line,message", [
    ("simulate --duration 1e9", "--duration must be in"),
    ("import {tmp}/nope.mcap --out {tmp}/imp", "nope.mcap"),
    ("identify {zero_thrust} --out {tmp}/p.toml", "thrust commands never change"),
])
def test_subprocess_errors_are_one_line(line, message, files):
    res = subprocess.run([sys.executable, "-m", "fieldkit", *_argv(line, files)], capture_output=True, text=True,
                         cwd=ROOT)
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr.count("\n") == 1 and message in res.stderr and "Traceback" not in res.stderr


def test_debug_shows_the_traceback(files):
    res = subprocess.run([sys.executable, "-m", "fieldkit", "--debug", "simulate", "--scenario", "ocean"],
                         capture_output=True, text=True, cwd=ROOT)
    assert res.returncode != 0
    assert "Traceback (most recent call last)" in res.stderr and "ConfigError: unknown scenario 'ocean'" in res.stderr


def test_unexpected_exception_is_one_line_with_a_hint(monkeypatch, capsys):
    """A bug (not a FieldkitError) is still one line, exit 1, and points to --debug."""
    import fieldkit.sim

    def broken(*args, **kwargs):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(fieldkit.sim, "get_scenario", broken)
    assert main(["simulate", "--duration", "1"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "internal error: ZeroDivisionError" in err[0] and "--debug" in err[0]
    with pytest.raises(ZeroDivisionError):
        main(["--debug", "simulate", "--duration", "1"])


def test_no_temporary_left_by_refused_outputs(files):
    assert not [p for p in Path(files["tmp"]).rglob("*") if TMP_MARK in p.name]
