"""``fieldkit demo``: the day after a trial, end to end on the bundled recordings."""

from __future__ import annotations

from pathlib import Path

import typer

from fieldkit.cli.app import app


@app.command()
def demo(
    out: Path = typer.Option(Path("reports/demo"), "--out", help="Output folder (replaced when the demo completes)."),
    recordings: Path | None = typer.Option(None, help="Folder with paper_run/ and excitation_run.mcap "
                                                         "(default: the bundled recordings)."),
    json_out: bool = typer.Option(False, "--json", help="Print what was written as JSON."),
    workers: int | None = typer.Option(None, help="Processes the calibration runs on, this one included "
                                                  "(default: 2 on a machine with two cores or more, else 1; the "
                                                  "band is the same)."),
) -> None:
    """Inspect, import, identify, replay MPC vs MPC-CBF, report and write a Rerun recording."""
    from fieldkit.cli.import_run import one_blas_thread

    # before numpy: its small products gain nothing from a second BLAS thread, which spins on the core
    # the demo's helper process works on (0.5 s of the warm demo's wall time, 1.2 s of its CPU)
    one_blas_thread()
    from fieldkit.cli.common import check_output, option_in_range, print_json
    from fieldkit.demo import default_recordings_dir, run_demo

    if workers is not None:
        option_in_range("--workers", workers, 1, 256, low_open=False)
    check_output(out, [recordings or default_recordings_dir()])

    def progress(step: int, steps: int, what: str) -> None:
        if not json_out:
            typer.echo(f"[{step}/{steps}] {what}", err=True)

    result = run_demo(out, recordings, progress=progress, workers=workers)
    if json_out:
        print_json(result.to_dict())
        return
    for line in result.lines:
        typer.echo(line)
    typer.echo(result.timing_line(), err=True)
    typer.echo(f"report: {result.report}\nRerun recording: {result.rrd} (fieldkit view {result.rrd})")


@app.command("compile")
def compile_(
    recordings: Path | None = typer.Option(None, help="Folder with paper_run/ and excitation_run.mcap "
                                                         "(default: the bundled recordings)."),
    workers: int | None = typer.Option(None, help="Compiler processes at once (default: one per core, at most 4)."),
) -> None:
    """Compile the demo's solvers into the code cache once (several at a time), so the demo compiles nothing."""
    from fieldkit.cli.common import option_in_range
    from fieldkit.compile.codecache import cache_dir
    from fieldkit.demo import bundled_recordings, precompile_demo

    if workers is not None:
        option_in_range("--workers", workers, 1, 64, low_open=False)
    bundled_recordings(recordings)  # a missing recording is an error before any work is announced
    typer.echo(f"compiling the demo's solvers (casadi -> C -> gcc) into the code cache {cache_dir()}: about 10 s "
               "on 2 cores, once; later runs find them there", err=True)
    result = precompile_demo(recordings, workers=workers,
                             progress=lambda what, s: typer.echo(f"  {what}: ready ({s:.1f} s)", err=True))
    typer.echo(f"{len(result.built)} libraries compiled in {result.seconds:.1f} s, "
               f"{len(result.cached)} were already in {result.cache}")
