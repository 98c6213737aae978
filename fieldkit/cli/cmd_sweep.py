"""``fieldkit sweep``: controllers × disturbance scales × seeds, one stored task each, resumable."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from fieldkit.cli.app import app

if TYPE_CHECKING:
    from fieldkit.study.executor import Executor


@app.command()
def sweep(
    out: Path = typer.Option(..., help="Sweep folder: tasks/<id>.parquet per finished run, result.json. "
                                       "Rerunning into the same folder resumes (finished runs are skipped)."),
    scales: str = typer.Option("0.7:2.5:50", help="Disturbance scales: start:stop:count (inclusive) or a list "
                                                   "0.7,1.5,2.5."),
    seeds: str = typer.Option("1", help="Seeds: a count K (seeds 0..K-1) or a list 3,5,8. Every (scale, seed) "
                                         "draws its own water; every controller meets the same water there."),
    controllers: str = typer.Option("mpc,mpc-cbf,mpc-stiff,mpc-cbf-weighted",
                                    help="Registered controllers, comma-separated (default: the paper's pair "
                                         "plus the stiff NMPC and the weighted CBF as honest baselines)."),
    scenario: str = typer.Option("paper", help="Tracking scenario: paper | calm."),
    duration: float | None = typer.Option(None, help="Run length in seconds (default: the scenario's, 100 s)."),
    params: Path | None = typer.Option(None, help="Vessel parameters TOML (its [vessel] table), for the "
                                                     "plant and the controllers."),
    t_start: float = typer.Option(0.0, help="Score MAE and effort over t >= T (seconds)."),
    workers: int | None = typer.Option(None, help="Local worker processes (default: one per CPU; 1 runs "
                                                     "in this process), or LocalCluster workers."),
    scheduler: str | None = typer.Option(None, help="Dask scheduler tcp://HOST:PORT, or 'local' to start "
                                                       "a LocalCluster on 127.0.0.1."),
    json_out: bool = typer.Option(False, "--json", help="Print the rows and the summary as JSON."),
) -> None:
    """Sweep the disturbance scale: how much closer does MPC-CBF track than MPC, for how much effort?"""
    from fieldkit.cli.common import check_output, option_in_range, print_json, progress_after
    from fieldkit.control.registry import check_controller_names
    from fieldkit.jsonutil import json_safe
    from fieldkit.model.params import VesselParams
    from fieldkit.study.sweep import SweepSpec, parse_scales, parse_seeds, run_sweep
    from fieldkit.study.sweep_summary import format_summary
    from fieldkit.validate import MAX_DURATION_S, check_duration

    if duration is not None:
        check_duration("--duration", duration)
    option_in_range("--t-start", t_start, 0, MAX_DURATION_S, "s", low_open=False)
    check_output(out, [params])
    spec = SweepSpec(scales=parse_scales(scales), seeds=parse_seeds(seeds), controllers=check_controller_names(controllers),
                     scenario=scenario, duration_s=duration,
                     params=VesselParams.load(params) if params else VesselParams(), t_start_s=t_start)
    with _executor(workers, scheduler) as executor, progress_after("sweep", enabled=not json_out) as progress:
        result = run_sweep(spec, out, executor, progress)
    if json_out:
        from fieldkit.results.types import SweepSummary

        print_json(json_safe({"out": str(out), **SweepSummary.from_dict(result).to_dict()}))
        return
    from fieldkit.safe_text import escape

    for bad in result.get("rejected_task_files") or ():
        typer.echo(f"warning: reran {escape(bad['task_id'])}: its stored task file was unusable "
                   f"({escape(bad['reason'])})", err=True)
    typer.echo(format_summary(result) + f"\nwrote {escape(out)}")


def _executor(workers: int | None, scheduler: str | None) -> Executor:
    """The executor of ``--workers`` / ``--scheduler`` (shared with ``reproduce``)."""
    from fieldkit.errors import ConfigError
    from fieldkit.study.executor import make_executor

    if scheduler and scheduler != "local" and workers is not None:
        raise ConfigError("--workers sets local processes or LocalCluster workers; a remote scheduler has its own")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {workers}")
    return make_executor(workers, scheduler)
