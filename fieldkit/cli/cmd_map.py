"""``fieldkit map``: propose a commented topic mapping for a recording."""

from __future__ import annotations

from pathlib import Path

import typer

from fieldkit.cli.app import app


@app.command("map")
def map_(
    paths: list[Path] = typer.Argument(..., help="A ROS1 .bag (or split parts), a rosbag2 directory or .mcap file(s)."),
    out: Path | None = typer.Option(None, "--out", help="Write the mapping TOML here (default: print it)."),
    json_out: bool = typer.Option(False, "--json", help="Print the roles, every candidate and the warnings as JSON."),
) -> None:
    """Propose a mapping TOML: every candidate topic per role with its score and why, plausibility warnings."""
    from fieldkit.cli.common import check_output, print_capabilities, print_json
    from fieldkit.config import check_toml_target
    from fieldkit.io.assist import propose_mapping, render_mapping, write_mapping
    from fieldkit.safe_text import escape

    if out is not None:  # before reading the recording
        check_output(out, list(paths), file=True)
        check_toml_target(out, "mapping file")
    proposal = propose_mapping(paths)
    if out is not None:
        write_mapping(proposal, out)
    if json_out:
        print_json({**proposal.to_dict(), "out": str(out) if out is not None else None})
    elif out is None:
        typer.echo(render_mapping(proposal), nl=False)
    else:
        typer.echo(f"wrote {escape(out)}: {len(proposal.roles)} roles, {len(proposal.findings)} warnings")
        print_capabilities(proposal.capabilities)
