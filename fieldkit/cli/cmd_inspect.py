"""``fieldkit inspect``: what is in a recording, and what is wrong with it."""

from __future__ import annotations

from pathlib import Path

import typer

from fieldkit.cli.app import app


@app.command()
def inspect(
    paths: list[Path] = typer.Argument(..., help="A ROS1 .bag (or split parts), a rosbag2 directory or .mcap file(s)."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary."),
) -> None:
    """List topics, types, counts and rates, and audit the data quality."""
    from fieldkit.cli.common import print_json
    from fieldkit.io.audit import inspect_recording

    report = inspect_recording(paths)
    if json_out:
        print_json(report)
        return
    typer.echo(f"{report['format']}: {report['message_count']} messages over {report['duration_s']:.3f} s")
    width = max((len(t["name"]) for t in report["topics"]), default=5)
    for t in report["topics"]:
        typer.echo(f"  {t['name']:<{width}}  {t['type']:<40} {t['count']:>9}  {t['rate_hz']:9.3f} Hz")
    for f in report["findings"]:
        if f["kind"] != "rate":
            typer.echo(f"  [{f['severity']}] {f['kind']} {f['topic'] or ''}: {f['detail']}")
