"""``fieldkit identify``: re-identify the hydrodynamic parameters from a recording."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from fieldkit.cli.app import app


def read_for_identification(paths: list[Path], mapping=None):
    """A :class:`~fieldkit.io.recording.Recording` from bag(s), or from the ``aligned.parquet`` of ``fieldkit import``."""
    from fieldkit.errors import RecordingError

    if len(paths) == 1:
        path = paths[0]
        aligned = path / "aligned.parquet" if path.is_dir() else path
        if aligned.suffix == ".parquet" and aligned.is_file():
            return _read_aligned(aligned)
    missing = [str(p) for p in paths if not p.exists()]
    if missing:
        raise RecordingError(f"recording not found: {', '.join(missing)}")
    try:
        from fieldkit.io import open_recording
    except ImportError:
        raise RecordingError("reading bags needs fieldkit.io.open_recording, which this installation lacks; "
                             "pass the aligned.parquet written by `fieldkit import` instead") from None
    return open_recording([str(p) for p in paths], mapping=mapping)


def _read_aligned(path: Path):
    """An aligned table (``t_s`` index or column; x, y, psi, u, v, r, f1..f4) as a Recording."""
    import pandas as pd

    from fieldkit.errors import RecordingError
    from fieldkit.io.recording import STATE_COLUMNS, THRUST_COLUMNS, Recording

    try:
        df = pd.read_parquet(path)
    except (OSError, ValueError) as err:
        raise RecordingError(f"cannot read {path}: {err}") from err
    if "t_s" in df.columns:
        df = df.set_index("t_s")
    missing = [c for c in (*STATE_COLUMNS[3:], *THRUST_COLUMNS) if c not in df.columns]
    if missing:
        raise RecordingError(f"{path} lacks column(s) {', '.join(missing)} needed for identification")
    state_cols = [c for c in STATE_COLUMNS if c in df.columns]
    return Recording({"state": df[state_cols], "thrust": df[list(THRUST_COLUMNS)]},
                     {"source": str(path), "t0_ns": 0})


@app.command()
def identify(
    paths: list[Path] = typer.Argument(..., help="Recording: bag file(s)/directory, or an aligned.parquet "
                                                 "(or its directory) written by `fieldkit import`."),
    out: Path = typer.Option(..., "--out", help="Write the identified parameters here (TOML, [vessel] table; "
                                                "`fieldkit simulate --params` loads it)."),
    mapping: Optional[Path] = typer.Option(None, help="Topic mapping TOML for reading bags."),
    odom: Optional[str] = typer.Option(None, "--odom", help="nav_msgs/Odometry topic of the vessel state."),
    pose: Optional[str] = typer.Option(None, "--pose", help="PoseStamped / PoseWithCovarianceStamped topic."),
    twist: Optional[str] = typer.Option(None, "--twist", help="TwistStamped topic (body-frame velocities)."),
    thrust: Optional[str] = typer.Option(None, "--thrust", help="Float32/Float64MultiArray topic of f1..f4 [N]."),
    segment_s: float = typer.Option(20.0, help="Fit segment length [s] (own initial state and bias each)."),
    holdout: float = typer.Option(0.2, help="Fraction of the run kept (at its end) for validation."),
    loss: str = typer.Option("linear", help="linear | soft_l1 | huber | cauchy | arctan"),
    fit_geometry: bool = typer.Option(False, help="Also fit the thruster lever arms a_d, b_d."),
    fit_thrust_gains: bool = typer.Option(False, help="Also fit the gains of f2..f4 relative to f1."),
    params: Optional[Path] = typer.Option(None, help="Prior parameters TOML (unfitted values, thrust bound, "
                                                     "validation baseline; default: the paper's)."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary."),
) -> None:
    """Identify m11, m22, m33, d11, d22, d33 with 95 % intervals and validate on the end of the run."""
    from fieldkit.cli.common import check_writable, print_json, topic_mapping
    from fieldkit.model.params import VesselParams
    from fieldkit.sysid import identify as run_identify

    check_writable(out)
    base = VesselParams.load(params) if params else VesselParams()
    roles = topic_mapping(mapping, odom=odom, pose=pose, twist=twist, thrust=thrust)
    rec = read_for_identification(list(paths), roles)
    result = run_identify(rec, segment_s=segment_s, holdout=holdout, loss=loss, fit_geometry=fit_geometry,
                          fit_thrust_gains=fit_thrust_gains, base=base)
    result.save(out, source=", ".join(str(p) for p in paths))
    if json_out:
        print_json({"path": str(out), **result.to_dict()})
        return
    for e in result.estimates:
        typer.echo(f"{e.name:>4} = {e.value:9.4f} ± {e.std:.4f}   95 % CI [{e.ci95[0]:.4f}, {e.ci95[1]:.4f}]")
    v = result.validation
    if v is not None:
        typer.echo(f"validation ({v.windows} windows, {v.duration_s:.0f} s): NRMSE u {v.nrmse['u']:.3f} "
                   f"v {v.nrmse['v']:.3f} r {v.nrmse['r']:.3f}; simulated position MAE {v.sim_mae_m:.3f} m "
                   f"(prior parameters {v.baseline_sim_mae_m:.3f} m)")
    for w in result.warnings:
        typer.echo(f"warning: {w}", err=True)
    typer.echo(f"wrote {out}")
