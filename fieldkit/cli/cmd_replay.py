"""``fieldkit replay``: counterfactual replay of a logged run under other controllers."""

from __future__ import annotations

from pathlib import Path

import typer

from fieldkit.cli.app import app
from fieldkit.errors import ConfigError


@app.command()
def replay(
    path: Path = typer.Argument(..., help="Recording: bag file(s)/directory or bare MCAP, or a folder written by "
                                          "`fieldkit import`."),
    controllers: str = typer.Option("mpc,mpc-cbf", help="Comma-separated registered controllers to replay."),
    mode: str = typer.Option("closed-loop", help="closed-loop (re-simulate with the reconstructed disturbance) "
                                                 "| open-loop (commands at the logged states)."),
    params: Path | None = typer.Option(None, help="Parameter file ([vessel], [sysid] thrust gains and "
                                                     "covariance), e.g. from `fieldkit identify`."),
    ensemble: int | None = typer.Option(None, help="Draw N parameter sets from the file's covariance and "
                                                      "report medians with 95 % bands."),
    logged_controller: str | None = typer.Option(None, help="The controller that ran (default: named by "
                                                                "/controller/info)."),
    seed: int = typer.Option(0, help="Seed of the ensemble draws and of the calibration twins."),
    calibrate: int = typer.Option(0, help="Twin calibration: simulate K synthetic twins of the trial, run the "
                                          "replay on each where the truth is known, and widen the 95 % band by "
                                          "its own errors (0 = off; 8 took 20 s for a 100 s run with --ensemble 8)."),
    current: str = typer.Option("estimated", help="estimated (the current split off the disturbance and applied "
                                                  "as a velocity) | lumped (the whole disturbance as a force)."),
    workers: int = typer.Option(1, help="Processes the calibration runs on, this one included: with 2 or more, "
                                        "the twins' true runs run beside the replay of the trial and the twins' "
                                        "replays are split between the processes (the band is the same)."),
    scheduler: str | None = typer.Option(None, help="Dask scheduler (tcp://host:8786, or local) for the "
                                                   "calibration twins' replays."),
    w_bar: str = typer.Option("deployed", "--w-bar", help="CBF robust margin: deployed (from the controller "
                                                          "config, the controller info or the defaults) | observed "
                                                          "(fitted to the reconstructed disturbance)."),
    solver: str | None = typer.Option(None, help="NMPC solver: rti | converged."),
    controller_config: Path | None = typer.Option(None, help="TOML with [nmpc] and/or [cbf] settings."),
    t_start: float = typer.Option(0.0, "--t-start", help="Start of the metrics window [s] (the paper's field "
                                                         "numbers use 15)."),
    mapping: Path | None = typer.Option(None, help="Topic mapping TOML for reading the recording."),
    bags: bool = typer.Option(True, help="Also write every run as a rosbag2-MCAP bag under DIR/bags."),
    out: Path = typer.Option(..., "--out", help="Result folder (result.json, runs/, disturbance.parquet, bags/)."),
    json_out: bool = typer.Option(False, "--json", help="Print the JSON summary."),
) -> None:
    """Replay a logged run under other controllers, with the closure error and (optionally) an ensemble band."""
    from fieldkit.cli.common import check_output, option_in_range, print_json, progress_after
    from fieldkit.jsonutil import json_safe
    from fieldkit.replay import replay as run_replay
    from fieldkit.replay.api import MAX_ENSEMBLE
    from fieldkit.replay.result import check_replaceable
    from fieldkit.validate import MAX_DURATION_S, MAX_SEED

    option_in_range("--ensemble", ensemble, 1, MAX_ENSEMBLE, low_open=False)
    option_in_range("--seed", seed, 0, MAX_SEED, low_open=False)
    option_in_range("--workers", workers, 1, 256, low_open=False)
    if calibrate:
        from fieldkit.replay.calibrate import MAX_TWINS

        option_in_range("--calibrate", calibrate, 2, MAX_TWINS, low_open=False)
    option_in_range("--t-start", t_start, 0.0, MAX_DURATION_S, "s", low_open=False)
    check_output(out, [path, params, controller_config, mapping])
    check_replaceable(out)  # fail before any work; an earlier replay result there is replaced atomically
    from fieldkit.recording.recording import Recording

    source: Recording | Path = path
    if mapping is not None:
        from fieldkit.io.export import is_import_dir

        if is_import_dir(path):
            raise ConfigError(f"{path} is an import folder, already mapped: give --mapping to `fieldkit import` "
                              "and replay the new import, or replay the recording itself with --mapping")
        from fieldkit.io import open_recording

        source = open_recording(path, mapping)
    with progress_after(f"replaying {path.name}", enabled=not json_out) as progress:
        result = run_replay(source, controllers.split(","), mode=mode, params=params, ensemble=ensemble,
                            logged_controller=logged_controller, seed=seed, solver=solver,
                            config=controller_config, t_start_s=t_start, progress=progress,
                            calibrate=calibrate or None, w_bar=w_bar, current=current, workers=workers,
                            scheduler=scheduler)
    result.save(out, bags=bags)
    if json_out:
        from fieldkit.results.types import ReplaySummary

        print_json(json_safe(ReplaySummary.from_dict(result.to_dict()).to_dict()))
        return
    for line in result.summary_lines():
        typer.echo(line)
    typer.echo(f"wrote {out}")
