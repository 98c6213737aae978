"""``fieldkit view``: open a Rerun recording in the viewer, or say how to."""

from __future__ import annotations

from pathlib import Path

import typer

from fieldkit.cli.app import app


@app.command()
def view(
    path: Path = typer.Argument(..., help="A .rrd file written by fieldkit report --rrd or fieldkit demo."),
    spawn: bool = typer.Option(True, help="Start the Rerun viewer when this machine can show one."),
) -> None:
    """Open a .rrd in the Rerun viewer (when a display is available), otherwise print how to open it."""
    from fieldkit.safe_text import one_line
    from fieldkit.viz.view import open_viewer

    typer.echo(one_line(open_viewer(path, spawn=spawn).message))  # the file name may hold escapes
