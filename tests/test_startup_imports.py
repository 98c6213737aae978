"""What the hot commands import, read from ``python -X importtime`` of the real process.

``fieldkit import --help`` must answer without any of the numeric or I/O stacks
(nor pydantic, which typer loads to coerce a non-bool option value);
``fieldkit import`` of a small bag needs numpy, pandas, pyarrow (the tables and
their parquet files) and the readers, but none of the solvers, the report, the
viewer or the cluster. A module listed here that comes back on either path
(a module-level import added somewhere below the command) fails the test,
named. The start-up time itself is measured by scripts/bench_import.py, not here.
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
#: Off the path of importing a bag (no mapping file given): solvers, report, viewer, cluster, TOML. (rich is on
#: it: the import ends with the capability table.)
NOT_FOR_IMPORT = {"casadi", "scipy", "osqp", "matplotlib", "rerun", "dask", "distributed", "duckdb",
                  "tomllib", "fieldkit.control", "fieldkit.sim", "fieldkit.sysid", "fieldkit.replay",
                  "fieldkit.report", "fieldkit.viz", "fieldkit.study"}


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
    assert {"pandas", "pyarrow", "fieldkit.io.importer"} <= names  # the path really imported the bag
    assert (tmp_path / "out" / "aligned.parquet").is_file()
    came_back = sorted(NOT_FOR_IMPORT & names)
    assert not came_back, f"`fieldkit import` of a bag imports {came_back}"
