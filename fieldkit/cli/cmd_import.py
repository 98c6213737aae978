"""``fieldkit import``: a recording -> aligned and per-signal parquet tables plus an audit.

The body is :func:`fieldkit.cli.import_run.run_import`; a well-formed command
line reaches it without typer (:func:`fieldkit.cli.import_run.parse_import`),
anything else through this declaration.
"""

from __future__ import annotations

from pathlib import Path

import typer

from fieldkit.cli.app import app
from fieldkit.cli.common import role_options
from fieldkit.cli.import_run import IMPORT_ROLES, run_import


@app.command("import")
@role_options(*IMPORT_ROLES)
def import_(
    paths: list[Path] = typer.Argument(..., help="A ROS1 .bag (or split parts), a rosbag2 directory or .mcap file(s)."),
    out: Path = typer.Option(..., "--out", help="Output directory (created; may hold an earlier import only)."),
    mapping: Path | None = typer.Option(None, "--mapping", help="Topic mapping TOML (see README)."),
    rate: float | None = typer.Option(None, "--rate", help="Rate of aligned.parquet [Hz] (default: the state's)."),
    max_gap: float | None = typer.Option(None, "--max-gap", help="Longest hole bridged in aligned.parquet [s] "
                                            "(default: 3 sample intervals, at least 0.5 s)."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary."),
    roles: dict[str, str | None] | None = None,
) -> None:
    """Import a recording into aligned tables (internal frame) with a data-quality audit."""
    run_import(paths, out, mapping, rate, max_gap, json_out, roles)
