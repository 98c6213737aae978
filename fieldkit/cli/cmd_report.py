"""``fieldkit report``: one HTML page (plus Markdown and JSON, and optionally a Rerun .rrd) of a result."""

from __future__ import annotations

from pathlib import Path

import typer

from fieldkit.cli.app import app
from fieldkit.errors import ConfigError


@app.command()
def report(
    path: Path = typer.Argument(..., help="A result: an import folder, a params TOML from identify, or a replay / "
                                          "sweep / reproduce / demo folder."),
    out: Path = typer.Option(..., "--out", help="Report folder (report.html, report.md, report.json, figures/)."),
    rrd: Path | None = typer.Option(None, "--rrd", help="Also write the runs as a Rerun recording here (.rrd)."),
    recording: Path | None = typer.Option(None, "--recording", help="For an identification: the recording it was "
                                             "fitted on (adds the validation simulation and residuals)."),
    t_start: float | None = typer.Option(None, "--t-start", help="Start of the metrics window [s] (default: the "
                                            "result's, else 15 s as in the paper's field numbers)."),
    figures: str = typer.Option("png", "--figures", help="Figure file formats, comma-separated: png (200 dpi, "
                                                         "always written), svg, pdf (vector, for a paper)."),
    json_out: bool = typer.Option(False, "--json", help="Print what was written as JSON."),
) -> None:
    """Render a result as a self-contained HTML report, Markdown with figures, JSON and an optional .rrd."""
    import shlex
    import sys

    from fieldkit.atomic.owner import check_file, check_folder
    from fieldkit.cli.common import check_output, print_json
    from fieldkit.report import FIGURE_FORMATS, render_report

    formats = tuple(dict.fromkeys(f.strip().lower() for f in figures.split(",") if f.strip()))
    bad = [f for f in formats if f not in FIGURE_FORMATS]
    if bad or not formats:
        raise ConfigError(f"--figures {figures!r}: give one or more of {', '.join(FIGURE_FORMATS)}, comma-separated")
    check_output(out, [path, recording])
    check_folder(out, "report")  # before any work: only an earlier report fieldkit wrote is replaced
    if rrd is not None:
        if rrd.resolve().is_relative_to(out.resolve()):
            raise ConfigError(f"--rrd {rrd} lies inside --out {out}, which is replaced by the report folder; "
                              "write the .rrd beside it")
        check_output(rrd, [path, recording], file=True)
        from fieldkit.viz.rrdfile import is_fieldkit_rrd

        check_file(rrd, "rrd", is_fieldkit_rrd)  # only an .rrd fieldkit wrote is replaced

    rec = None
    if recording is not None:
        from fieldkit.io.export import open_recording_or_aligned

        rec = open_recording_or_aligned([recording])
    files = render_report(path, out, rrd=rrd, recording=rec, t_start_s=t_start, figures=formats,
                          command=shlex.join(["fieldkit", *sys.argv[1:]]))
    if json_out:
        print_json(files.to_dict())
        return
    typer.echo(f"{files.kind} report: {files.html} (+ report.md, report.json, {len(files.figures)} figure files)"
               + (f"; Rerun recording: {files.rrd} (fieldkit view {files.rrd})" if files.rrd else ""))
