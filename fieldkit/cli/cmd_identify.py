"""``fieldkit identify``: re-identify the hydrodynamic parameters from a recording."""

from __future__ import annotations

from pathlib import Path

import typer

from fieldkit.cli.app import app
from fieldkit.cli.common import role_options


@app.command()
@role_options("odom", "pose", "twist", "thrust")
def identify(
    paths: list[Path] = typer.Argument(..., help="Recording: bag file(s)/directory, or an aligned.parquet "
                                                 "(or its directory) written by `fieldkit import`."),
    out: Path = typer.Option(..., "--out", help="Write the identified parameters here (TOML, [vessel] table; "
                                                "`fieldkit simulate --params` loads it)."),
    mapping: Path | None = typer.Option(None, help="Topic mapping TOML for reading bags."),
    segment_s: float = typer.Option(20.0, help="Fit segment length [s] (own initial state and bias each)."),
    holdout: float = typer.Option(0.2, help="Fraction of the run kept (at its end) for validation."),
    loss: str = typer.Option("linear", help="linear | soft_l1 | huber | cauchy | arctan"),
    fit_geometry: bool = typer.Option(False, help="Also fit the thruster lever arms a_d, b_d."),
    fit_thrust_gains: bool = typer.Option(False, help="Also fit the gains of f2..f4 relative to f1."),
    params: Path | None = typer.Option(None, help="Prior parameters TOML (unfitted values, thrust bound, "
                                                  "validation baseline; default: the paper's)."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary."),
    roles: dict[str, str | None] | None = None,
) -> None:
    """Identify m11, m22, m33, d11, d22, d33 with 95 % intervals and validate on the end of the run."""
    from fieldkit.cli.common import check_output, print_json, topic_mapping
    from fieldkit.io.export import open_recording_or_aligned
    from fieldkit.model.params import VesselParams
    from fieldkit.safe_text import escape
    from fieldkit.sysid import identify as run_identify
    from fieldkit.sysid.result import check_parameter_target

    check_output(out, [*paths, mapping, params], file=True)  # never over an input, before any work
    check_parameter_target(out)
    base = VesselParams.load(params) if params else VesselParams()
    rec = open_recording_or_aligned(paths, topic_mapping(mapping, **(roles or {})))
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
        typer.echo(f"warning: {escape(w)}", err=True)
    typer.echo(f"wrote {out}")
