"""``fieldkit import``: a recording -> aligned and per-signal parquet tables plus an audit."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from fieldkit.cli.app import app
from fieldkit.cli.common import role_options


@app.command("import")
@role_options("odom", "pose", "twist", "thrust", "reference", "imu")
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
    from fieldkit.cli.cmd_inspect import finding_line
    from fieldkit.cli.common import check_output, option_in_range, print_capabilities, print_json, topic_mapping
    from fieldkit.io.capability import Capability, CapabilityTable
    from fieldkit.io.export import MAX_GAP_S, MAX_RATE_HZ, check_export_dir, export_tables
    from fieldkit.io.importer import open_recording
    from fieldkit.io.state import state_source_lines
    from fieldkit.safe_text import escape

    option_in_range("--rate", rate, 0, MAX_RATE_HZ, "Hz", low_open=True)  # before reading the recording
    option_in_range("--max-gap", max_gap, 0, MAX_GAP_S, "s", low_open=True)
    check_output(out, [*paths, mapping])
    check_export_dir(out)
    rec = open_recording(paths, topic_mapping(mapping, **(roles or {})))
    for line in rec.meta.get("mapping_description", ()):  # the roles used (guessed or mapped) and notes
        print(f"fieldkit: {escape(line)}", file=sys.stderr)
    for line in state_source_lines(rec.meta.get("state_sources", {})):
        print(f"fieldkit: {escape(line)}", file=sys.stderr)
    summary = export_tables(rec, out, rate, max_gap)
    if json_out:
        print_json(summary.to_dict())
        return
    worst = [f for f in summary.findings if f["severity"] != "info"]
    typer.echo(f"wrote {summary.rows} rows x {len(summary.columns)} columns ({summary.duration_s:.2f} s) and "
               f"{len(summary.files) - 1} more files to {out}; {len(worst)} warning/error findings (audit.json)")
    for f in worst:
        typer.echo(finding_line(f))
    print_capabilities(CapabilityTable(tuple(Capability(**c) for c in summary.capabilities)))
