"""What the hot commands import, read from ``python -X importtime`` of the real process.

``fieldkit import --help`` must answer without any of the numeric or I/O stacks
(nor pydantic, which typer loads to coerce a non-bool option value);
``fieldkit import`` of a small bag needs numpy, pyarrow (its parquet files)
and the readers, but none of the solvers, the report, the viewer or the
cluster, and (issue 20) neither pandas (the tables stay NumPy columns and
pyarrow writes them), nor typer, click or pydantic (a well-formed command
line is read by fieldkit.cli.import_run), nor rich (a piped capability table
is drawn as plain text), nor pyarrow.parquet and its file systems (the
compiled parquet writer is used directly), nor numpy.ma (np.unique, np.median
and np.percentile import it; fieldkit.recording.arrays gives their values), nor the controllers and the
vessel model (the capability table needs the controllers' names only), nor, for an MCAP file, the ROS1
reader and the salvage of damaged files; and a replay imports neither scipy.signal nor
scipy.integrate. A module listed here that comes back on any path (a module-level import added
somewhere below the command) fails the test, named. The start-up time itself is measured by scripts/bench_import.py, not here.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from bags import odom_stream, write_mcap

from fieldkit.io.readers.typestores import default_store

ROOT = Path(__file__).resolve().parents[1]
#: Off the path of `fieldkit import --help` (and of every command's help).
NOT_FOR_HELP = {"numpy", "pandas", "pyarrow", "pydantic", "rosbags", "yaml", "tomllib", "casadi", "scipy", "osqp",
                "matplotlib", "rerun", "dask", "distributed", "rich", "duckdb", "fieldkit.recording.recording",
                "fieldkit.io.importer"}
#: Off the path of importing a bag (no mapping file given, output piped): solvers, report, viewer, cluster, TOML,
#: the DataFrame stack, the CLI framework and its validation, the terminal renderer.
NOT_FOR_IMPORT = {"casadi", "scipy", "osqp", "matplotlib", "rerun", "dask", "distributed", "duckdb",
                  "tomllib", "fieldkit.sim", "fieldkit.sysid", "fieldkit.replay",
                  "fieldkit.report", "fieldkit.viz", "fieldkit.study",
                  "pandas", "pyarrow.pandas_compat", "fieldkit.recording.recording", "typer", "click", "pydantic",
                  "pydantic_core", "fieldkit.cli.app", "fieldkit.cli.commands", "rich", "importlib.metadata",
                  "pyarrow.parquet", "pyarrow.fs", "numpy.ma"} | {
    # the controllers and the vessel model: the capability table needs only the controllers' names
    f"fieldkit.control.{m}" for m in ("base", "baseline", "batch", "cbf", "cbf_qp", "nmpc", "registry", "excitation")
} | {"fieldkit.model.params", "fieldkit.model.dynamics"}
#: Off the path of importing an MCAP file with its summary: the ROS1 reader, and the salvage of damaged files.
NOT_FOR_MCAP = {"fieldkit.io.readers.ros1file", "fieldkit.io.readers.ros1_records", "fieldkit.io.readers.salvage",
                "fieldkit.io.readers.rosbag2_sqlite"}


def _imported(*args: str) -> set[str]:
    """Every module the command imported (full dotted names and their top-level packages)."""
    env = {**os.environ, "CI": "1"}
    proc = subprocess.run([sys.executable, "-X", "importtime", "-m", "fieldkit", *args], capture_output=True,
                          text=True, cwd=ROOT, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    names = {line.rsplit("|", 1)[-1].strip() for line in proc.stderr.splitlines() if line.startswith("import time:")}
    assert "fieldkit.cli" in names  # the listing is there at all
    return names | {".".join(n.split(".")[:k]) for n in names for k in (1, 2)}


def test_import_help_leaves_the_heavy_stacks_out():
    came_back = sorted(NOT_FOR_HELP & _imported("import", "--help"))
    assert not came_back, f"`fieldkit import --help` imports {came_back}"


def test_import_of_a_small_bag_leaves_solvers_report_and_viewer_out(tmp_path):
    store = default_store("cdr")
    bag = write_mcap(tmp_path / "run.mcap", [odom_stream(store, n=200)])
    names = _imported("import", str(bag), "--out", str(tmp_path / "out"))
    assert {"numpy", "pyarrow", "fieldkit.io.importer", "fieldkit.io.export"} <= names  # it really imported the bag
    assert (tmp_path / "out" / "aligned.parquet").is_file()
    came_back = sorted((NOT_FOR_IMPORT | NOT_FOR_MCAP) & names)
    assert not came_back, f"`fieldkit import` of a bag imports {came_back}"


def test_import_of_a_recording_with_every_role_leaves_pandas_typer_and_rich_out(tmp_path):
    """The bundled paper run (state, thrust, reference, imu, disturbance + current, controller) with the --json
    summary and a role flag: every table builder and option of the import, still without pandas or typer."""
    names = _imported("import", str(ROOT / "recordings" / "paper_run"), "--out", str(tmp_path / "out"),
                      "--odom", "/vessel/odom", "--json")
    assert (tmp_path / "out" / "disturbance.parquet").is_file() and (tmp_path / "out" / "controller.parquet").is_file()
    came_back = sorted(NOT_FOR_IMPORT & names)
    assert not came_back, f"`fieldkit import` of the paper run imports {came_back}"


def test_a_malformed_import_line_still_gets_typers_usage_error(tmp_path):
    """The hand-read command line hands anything it does not know to typer, which answers as for every command."""
    env = {**os.environ, "CI": "1"}
    proc = subprocess.run([sys.executable, "-m", "fieldkit", "import", str(tmp_path / "x.mcap"), "--out",
                           str(tmp_path / "o"), "--rate", "fast"], capture_output=True, text=True, cwd=ROOT, env=env)
    assert proc.returncode == 2 and "--rate" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


#: Off the path of a replay (issue 20): scipy.signal takes 0.5-0.9 s to import and the replay needed four of its
#: functions (fieldkit.replay.filters computes them); scipy.integrate and scipy.stats for one function each.
NOT_FOR_REPLAY = {"scipy.signal", "scipy.integrate", "scipy.stats"}


def test_a_replay_with_the_imu_fusion_leaves_scipy_signal_out(tmp_path):
    """The bundled paper run (IMU fused: Savitzky-Golay derivatives, the zero-phase Butterworth low-pass, the
    trapezoid integral; the current's smoothing; the closure error's smoothed track) replayed under MPC."""
    names = _imported("replay", str(ROOT / "recordings" / "paper_run"), "--controllers", "mpc", "--no-bags",
                      "--out", str(tmp_path / "replay"))
    assert (tmp_path / "replay" / "result.json").is_file()
    assert {"fieldkit.replay.inertial", "fieldkit.replay.filters", "scipy.linalg"} <= names  # it fused the IMU
    came_back = sorted(NOT_FOR_REPLAY & names)
    assert not came_back, f"`fieldkit replay` imports {came_back}"
