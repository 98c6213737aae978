"""``fieldkit view``: open a Rerun recording in the viewer, serve it to a browser, or say how to."""

from __future__ import annotations

from pathlib import Path

import typer

from fieldkit.cli.app import app


@app.command()
def view(
    path: Path = typer.Argument(..., help="A .rrd file written by fieldkit report --rrd or fieldkit demo."),
    spawn: bool = typer.Option(True, help="Start the Rerun viewer when this machine can show one."),
    web: bool = typer.Option(False, "--web", help="Serve the recording to a browser (the Rerun web viewer, "
                                                  "`rerun --serve-web`) until Ctrl-C; works without a display."),
    web_port: int = typer.Option(9090, "--web-port", help="HTTP port of the web viewer (with --web)."),
    grpc_port: int = typer.Option(9876, "--grpc-port", help="gRPC port the web viewer reads the recording from "
                                                            "(with --web)."),
) -> None:
    """Open a .rrd in the Rerun viewer (when a display is available), serve it with --web, or print how to open it."""
    from fieldkit.cli.common import option_in_range
    from fieldkit.safe_text import one_line

    if web:
        from fieldkit.viz.view import serve_web

        option_in_range("--web-port", web_port, 1, 65535, low_open=False)
        option_in_range("--grpc-port", grpc_port, 1, 65535, low_open=False)
        raise typer.Exit(serve_web(path, web_port, grpc_port, announce=lambda line: typer.echo(one_line(line))))
    from fieldkit.viz.view import open_viewer

    typer.echo(one_line(open_viewer(path, spawn=spawn).message))  # the file name may hold escapes
