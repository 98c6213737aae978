"""``fieldkit simulate``: a closed-loop run under a scenario, optionally written as a bag."""

from __future__ import annotations

from pathlib import Path

import typer

from fieldkit.cli.app import app
from fieldkit.errors import ConfigError
from fieldkit.io.layout import FORMATS


@app.command()
def simulate(
    scenario: str = typer.Option("paper", help="paper | excitation | calm"),
    controller: str = typer.Option("baseline", help="baseline | mpc | mpc-stiff | mpc-cbf | mpc-cbf-weighted"),
    disturbance_scale: float | None = typer.Option(None, help="Non-dimensional disturbance scale "
                                                      "(default: the scenario's; paper 1.0, excitation 0.3)."),
    seed: int = typer.Option(0, help="Seed of the disturbances (and the odometry noise)."),
    duration: float | None = typer.Option(None, help="Run length [s] (default: the scenario's)."),
    params: Path | None = typer.Option(None, help="Vessel parameters TOML ([vessel] table)."),
    out: Path | None = typer.Option(None, help="Write the run as a recording here."),
    format: str = typer.Option("rosbag2-mcap", "--format", help=" | ".join(FORMATS)),
    odom_noise: bool = typer.Option(True, help="SLAM-like noise on the logged odometry."),
    solver: str = typer.Option("rti", help="NMPC solver: rti (real-time iteration) | converged (IPOPT)."),
    controller_config: Path | None = typer.Option(None, help="TOML with [nmpc] and/or [cbf] settings."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary."),
) -> None:
    """Simulate a river run of the vessel and report MAE and control effort."""
    from fieldkit.cli.common import check_output, option_in_range, print_json, progress_after
    from fieldkit.control.registry import make_controller
    from fieldkit.metrics import controller_summary, tracking_metrics
    from fieldkit.model.params import VesselParams
    from fieldkit.sim import get_scenario, scenario_controller
    from fieldkit.sim import simulate as run_simulation
    from fieldkit.validate import MAX_DISTURBANCE_SCALE, MAX_SEED, check_duration

    option_in_range("--disturbance-scale", disturbance_scale, 0, MAX_DISTURBANCE_SCALE, low_open=False)
    if duration is not None:
        check_duration("--duration", duration)
    option_in_range("--seed", seed, 0, MAX_SEED, low_open=False)
    sc = get_scenario(scenario, disturbance_scale)
    if out is not None:
        from fieldkit.io.writers import output_path

        check_output(out, [params, controller_config])
        output_path(out, format)  # unknown format, wrong suffix, existing or unwritable target: before the run
    elif format not in FORMATS:
        raise ConfigError(f"unknown --format {format!r}; choose one of: {', '.join(FORMATS)}")
    gains = None
    if params:
        from fieldkit.model.paramfile import load_parameter_file

        loaded = load_parameter_file(params)
        vessel, gains = loaded.params, loaded.thrust_gains
    else:
        vessel = VesselParams()
    if sc.controller is not None:  # an open-loop scenario plays its own registered program
        ctrl = make_controller(sc.controller, vessel, duration_s=duration or sc.duration_s, seed=seed)
    else:
        ctrl = scenario_controller(controller, vessel, sc, solver=solver, config=controller_config)
    with progress_after(f"simulating {sc.name}", enabled=not json_out) as progress:
        rec = run_simulation(ctrl, sc, duration_s=duration, seed=seed, params=vessel, progress=progress,
                             thrust_gains=gains)
    metrics = tracking_metrics(rec)
    path = None
    if out is not None:
        from fieldkit.io.writers import write_recording

        path = str(write_recording(rec, out, format=format, odom_noise=odom_noise, seed=seed))
    summary = {"path": path, "controller": ctrl.name, "scenario": sc.name, "scale": sc.scale, "seed": seed,
               "metrics": {k: v for k, v in metrics.to_dict().items() if k != "t_start_s"},
               **controller_summary(rec)}
    if json_out:
        print_json(summary)
    else:
        m = metrics
        extra = ""
        if "relaxed_steps" in summary:
            extra = f", {summary['relaxed_steps']} relaxed step(s) ({100 * summary['relaxed_fraction']:.1f} %)"
            if summary["relaxed_flag"]:
                extra += " — more than 1 % of the steps were not CBF steps"
        typer.echo(f"{ctrl.name} on {sc.name} (scale {sc.scale:g}, seed {seed}): MAE {m.mae_m:.4f} m, "
                   f"effort {m.effort_n:.2f} N over {m.samples} samples at {m.rate_hz:.0f} Hz; solve "
                   f"{summary['solve_ms']['median']:.3f} ms median{extra}" + (f"; wrote {path}" if path else ""))
