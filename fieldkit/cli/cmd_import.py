"""``fieldkit import``: a recording -> aligned and per-signal parquet tables plus an audit."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

from fieldkit.cli.app import app


@app.command("import")
def import_(
    paths: list[Path] = typer.Argument(..., help="A ROS1 .bag (or split parts), a rosbag2 directory or .mcap file(s)."),
    out: Path = typer.Option(..., "--out", help="Output directory (created; may hold an earlier import only)."),
    mapping: Optional[Path] = typer.Option(None, "--mapping", help="Topic mapping TOML (see README)."),
    odom: Optional[str] = typer.Option(None, "--odom", help="nav_msgs/Odometry topic of the vessel state."),
    pose: Optional[str] = typer.Option(None, "--pose", help="PoseStamped / PoseWithCovarianceStamped topic."),
    twist: Optional[str] = typer.Option(None, "--twist", help="TwistStamped topic (body-frame velocities)."),
    thrust: Optional[str] = typer.Option(None, "--thrust", help="Float32/Float64MultiArray topic of f1..f4 [N]."),
    reference: Optional[str] = typer.Option(None, "--reference", help="Reference Odometry / PoseStamped topic."),
    imu: Optional[str] = typer.Option(None, "--imu", help="sensor_msgs/Imu topic."),
    rate: Optional[float] = typer.Option(None, "--rate", help="Rate of aligned.parquet [Hz] (default: the state's)."),
    max_gap: Optional[float] = typer.Option(None, "--max-gap", help="Longest hole bridged in aligned.parquet [s] "
                                            "(default: 3 sample intervals, at least 0.5 s)."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary."),
) -> None:
    """Import a recording into aligned tables (internal frame) with a data-quality audit."""
    from fieldkit.cli.common import print_json, topic_mapping
    from fieldkit.io.state import state_source_lines
    from fieldkit.errors import ConfigError
    from fieldkit.io.export import export_tables
    from fieldkit.io.open import open_recording

    if rate is not None and not rate > 0:
        raise ConfigError(f"--rate must be positive, got {rate}")
    roles = topic_mapping(mapping, odom=odom, pose=pose, twist=twist, thrust=thrust, reference=reference, imu=imu)
    rec = open_recording(paths, roles)
    for line in rec.meta.get("mapping_description", ()):  # the roles used (guessed or mapped) and notes
        print(f"fieldkit: {line}", file=sys.stderr)
    for line in state_source_lines(rec.meta.get("state_sources", {})):
        print(f"fieldkit: {line}", file=sys.stderr)
    summary = export_tables(rec, out, rate, max_gap)
    if json_out:
        print_json(summary.to_dict())
        return
    worst = [f for f in summary.findings if f["severity"] != "info"]
    typer.echo(f"wrote {summary.rows} rows x {len(summary.columns)} columns ({summary.duration_s:.2f} s) and "
               f"{len(summary.files) - 1} more files to {out}; {len(worst)} warning/error findings (audit.json)")
    for f in worst:
        typer.echo(f"  [{f['severity']}] {f['kind']} {f['topic'] or ''}: {f['detail']}")
