"""``fieldkit reproduce``: the paper's single run and sweep, side by side with the paper's numbers."""

from __future__ import annotations

from pathlib import Path

import typer

from fieldkit.cli.app import app


@app.command()
def reproduce(
    out: Path = typer.Option(..., help="Result folder: single/<controller>/ recordings, sweep/, result.json."),
    quick: bool = typer.Option(False, help="Sweep 3 scales instead of 10 (same range, run length and seeds)."),
    seed: int = typer.Option(0, help="First seed of the single runs and of the sweep."),
    seeds: int = typer.Option(5, help="Number of seeds (SEED … SEED+K-1): every figure is given with its "
                                      "spread over them."),
    workers: int | None = typer.Option(None, help="Local worker processes (default: one per CPU; 1 runs "
                                                     "in this process), or LocalCluster workers."),
    scheduler: str | None = typer.Option(None, help="Dask scheduler tcp://HOST:PORT, or 'local'."),
    json_out: bool = typer.Option(False, "--json", help="Print result.json's content."),
) -> None:
    """Reproduce the paper's simulation study: MPC vs MPC-CBF, plus the stiff NMPC and the weighted CBF.

    Single runs (paper scenario, scale 1, 100 s, 5 seeds; the first seed's stored in OUT/single/) and the sweep
    (10 scales x 5 seeds, an independent realisation each) in OUT/sweep/ (resumable).

    The table of fieldkit's numbers next to the paper's is printed and written to OUT/result.json.
    """
    from fieldkit.cli.cmd_sweep import _executor
    from fieldkit.cli.common import check_output, print_json, progress_after
    from fieldkit.jsonutil import json_safe
    from fieldkit.study.paper import format_table
    from fieldkit.study.paper import reproduce as run_reproduce

    check_output(out, [])
    with _executor(workers, scheduler) as executor, progress_after("reproduce", enabled=not json_out) as progress:
        result = run_reproduce(out, executor, quick=quick, seed=seed, seeds=seeds,
                               progress=progress)
    if json_out:
        from fieldkit.results.types import ReproduceSummary

        print_json(json_safe({"out": str(out), **ReproduceSummary.from_dict(result).to_dict()}))
    else:
        typer.echo(format_table(result) + f"\nwrote {out}")
