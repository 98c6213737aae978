"""``fieldkit inspect``: what is in a recording, and what is wrong with it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from fieldkit.cli.app import app
from fieldkit.cli.common import finding_line


@app.command()
def inspect(
    paths: list[Path] = typer.Argument(..., help="A ROS1 .bag (or split parts), a rosbag2 directory or .mcap file(s)."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary."),
) -> None:
    """List topics, types, counts and rates, and audit the data quality."""
    from fieldkit.cli.common import print_capabilities, print_json
    from fieldkit.io.audit import inspect_recording
    from fieldkit.safe_text import escape

    report = inspect_recording(paths)
    capabilities = recording_answers(paths)
    if json_out:
        print_json({**report, "capabilities": capabilities.to_dict()})
        return
    # every string here may come from the file: escaped, so it cannot move the cursor or forge a line
    typer.echo(f"{escape(report['format'])}: {report['message_count']} messages over {report['duration_s']:.3f} s")
    names = {t["name"]: escape(t["name"]) for t in report["topics"]}
    width = max((len(n) for n in names.values()), default=5)
    for t in report["topics"]:
        typer.echo(f"  {names[t['name']]:<{width}}  {escape(t['type']):<40} {t['count']:>9}  {t['rate_hz']:9.3f} Hz")
    for f in report["findings"]:
        if f["kind"] != "rate":
            typer.echo(finding_line(f))
    print_capabilities(capabilities)


def recording_answers(paths: list[Path]) -> Any:
    """The capability table of a recording opened with guessed roles (all *no* but the audit if that fails)."""
    from fieldkit.errors import FieldkitError
    from fieldkit.io.capability import Capability, CapabilityTable, recording_capabilities
    from fieldkit.io.importer import open_recording

    try:
        return recording_capabilities(open_recording(paths))
    except FieldkitError as err:  # the audit above has said what is wrong with it
        why = str(err).splitlines()[0][:200]
        return CapabilityTable((Capability("audit", True, "see the findings above"),
                                *(Capability(n, False, why, "see the audit") for n in
                                  ("trajectory metrics", "identification", "open-loop replay", "closed-loop replay",
                                   "report"))))
