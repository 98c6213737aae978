"""Report sections of replay, sweep and reproduce result folders (the result-folder contract of issue 8)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from fieldkit.errors import RecordingError
from fieldkit.inputs import read_parquet
from fieldkit.io.recording import Recording
from fieldkit.report import figures as figs
from fieldkit.report.model import Cell, ReportBuilder, Section, Table
from fieldkit.report.recording_report import run_sections

__all__ = ["replay_sections", "sweep_sections", "reproduce_sections", "load_runs", "DISTURBANCE_COLUMNS"]

#: Columns a replay's ``disturbance.parquet`` must hold (the reconstructed τ̂ in the inertial frame).
DISTURBANCE_COLUMNS: tuple[str, ...] = ("X", "Y", "N")


def load_runs(folder: Path, names: list[str] | None = None) -> dict[str, Recording]:
    """The stored recordings ``folder/<name>/`` (all of them, or ``names`` in that order when present)."""
    from fieldkit.io.store import load_recording

    if not folder.is_dir():
        return {}
    present = sorted(p.name for p in folder.iterdir() if (p / "meta.json").is_file())
    order = [n for n in (names or []) if n in present] + [n for n in present if n not in (names or [])]
    return {n: load_recording(folder / n) for n in order}


def _band(band: Any, key: str) -> tuple[float, float] | None:
    if not isinstance(band, Mapping):
        return None
    v = band.get(key)
    if isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v):
        return float(v[0]), float(v[1])
    if isinstance(v, Mapping) and "lo" in v and "hi" in v:
        return float(v["lo"]), float(v["hi"])
    return None


def _differences(b: ReportBuilder, result: Mapping[str, Any], baseline: str) -> tuple[list[tuple[Cell, ...]], Table]:
    """The headline: each counterfactual against the logged run, with the closure error and the 95 % band."""
    closure = result.get("closure_error_m")
    lines: list[tuple[Cell, ...]] = []
    rows = []
    for name, d in (result.get("differences") or {}).items():
        mae, eff = d.get("mae_pct"), d.get("effort_pct")
        band = d.get("band95")
        line: list[Cell] = [f"{name} against the {baseline} run: MAE ", b.num(f"differences.{name}.mae_pct", mae, 1,
                                                                               "%", signed=True), " %"]
        mb, eb = _band(band, "mae_pct"), _band(band, "effort_pct")
        if mb:
            line += [" (95 % band ", b.num(f"differences.{name}.band95.mae_pct.lo", mb[0], 1, signed=True), " to ",
                     b.num(f"differences.{name}.band95.mae_pct.hi", mb[1], 1, signed=True), " %)"]
        line += [", effort ", b.num(f"differences.{name}.effort_pct", eff, 1, "%", signed=True), " %"]
        if eb:
            line += [" (95 % band ", b.num(f"differences.{name}.band95.effort_pct.lo", eb[0], 1, signed=True),
                     " to ", b.num(f"differences.{name}.band95.effort_pct.hi", eb[1], 1, signed=True), " %)"]
        line += ["; closure error ", b.num("closure_error_m", closure, 4), " m (how far the replay of the logged "
                 "controller is from the log: trust differences well above it)."]
        lines.append(tuple(line))
        rows.append((name, b.num(f"differences.{name}.mae_pct", mae, 1, signed=True),
                     f"{mb[0]:+.1f} … {mb[1]:+.1f}" if mb else "no ensemble",
                     b.num(f"differences.{name}.effort_pct", eff, 1, signed=True),
                     f"{eb[0]:+.1f} … {eb[1]:+.1f}" if eb else "no ensemble"))
    table = Table("Counterfactuals against the logged run", ("controller", "MAE [%]", "MAE 95 % band",
                                                             "effort [%]", "effort 95 % band"), tuple(rows),
                  "Negative MAE change: the controller would have tracked closer.")
    return lines, table


def _run_metric_rows(b: ReportBuilder, result: Mapping[str, Any]) -> Table | None:
    runs = result.get("runs") or {}
    keys = ("mae_m", "effort_n", "samples", "rate_hz")
    if not runs or not all(isinstance(m, Mapping) for m in runs.values()):
        return None
    rows = tuple((name, *[b.num(f"result.runs.{name}.{k}", m.get(k), 4 if k == "mae_m" else 2)
                          for k in keys]) for name, m in runs.items())
    return Table("Metrics as computed by the replay", ("run", "MAE [m]", "effort [N]", "N", "rate [Hz]"), rows,
                 f"Window t ≥ {float(result.get('t_start_s') or 0):g} s.")


def replay_sections(b: ReportBuilder, folder: Path, result: Mapping[str, Any], tag: str = "") -> list[Section]:

    t_start = float(result.get("t_start_s") or 0.0)
    names = ["logged", "closure", *list(result.get("controllers") or [])]
    runs = load_runs(folder / "runs", names)
    if not runs:
        raise RecordingError(f"{folder} holds no stored runs (runs/<name>/): it is not a complete replay result")
    mode = str(result.get("mode") or "closed-loop")
    head: list[Cell] = ["Replay of ", str(result.get("source") or "?"), " (", mode, "), logged controller ",
                        str(result.get("logged_controller") or "unknown"), ", parameters ",
                        str(result.get("params") or "the paper's"),
                        f", ensemble of {result['ensemble']} parameter draws" if result.get("ensemble") else "", "."]
    if result.get("stand_in"):
        head += [" Stand-in replay: the runs were re-simulated under the recording's own generated disturbance "
                 "(seed known), not under a disturbance reconstructed from the log."]
    sections = [Section("Replay", paragraphs=(tuple(head),))]
    if mode == "open-loop":
        rows = []
        for name, m in (result.get("runs") or {}).items():
            diff_n = list(m.get("rms_diff_n") or [None] * 4)
            rows.append((name, *[b.num(f"result.runs.{name}.rms_diff_n.f{i + 1}", v, 3)
                                 for i, v in enumerate(diff_n)],
                         b.num(f"result.runs.{name}.effort_n", m.get("effort_n"), 2),
                         b.num(f"result.runs.{name}.logged_effort_n", m.get("logged_effort_n"), 2)))
        commands = {n: r.table("thrust") for n, r in runs.items() if n != "logged"}
        figures: tuple[figs.Figure, ...] = ()
        if "logged" in runs and commands:
            figures = (figs.openloop_figure(runs["logged"].table("thrust"), commands, name=f"{tag}openloop.png"),)
        sections.append(Section("Open loop: commands at the logged states", tables=(Table(
            "RMS difference to the logged commands", ("controller", "f1 [N]", "f2 [N]", "f3 [N]", "f4 [N]",
                                                      "effort [N]", "logged effort [N]"), tuple(rows)),),
            figures=figures))
        return sections
    lines, diff_table = _differences(b, result, "logged")
    dist_file = folder / "disturbance.parquet"
    dist = read_parquet(dist_file, "disturbance table", DISTURBANCE_COLUMNS, numeric=True) \
        if dist_file.exists() else None
    rms = result.get("disturbance_rms_error")
    if isinstance(rms, Mapping) and rms:
        lines.append(("Reconstructed disturbance against the truth (simulated recording): RMS error ",
                      *[x for i, (k, v) in enumerate(rms.items())
                        for x in ((", " if i else ""), f"{k} ", b.num(f"disturbance_rms_error.{k}", v, 3))], "."))
    sections[0] = Section("Counterfactuals", paragraphs=(tuple(head), *lines),
                          tables=(diff_table,) if diff_table.rows else ())
    metrics = _run_metric_rows(b, result)
    sections += run_sections(b, runs, prefix="runs", t_start_s=t_start, baseline="logged" if "logged" in runs else None,
                             disturbance=dist, disturbance_frame="inertial frame (reconstructed τ̂ from the log)",
                             tag=tag)
    if metrics is not None:
        sections[1] = Section(sections[1].title, sections[1].paragraphs, sections[1].tables + (metrics,),
                              sections[1].figures)
    ens = folder / "ensemble.parquet"
    if ens.exists():
        df = read_parquet(ens, "ensemble table", ("member",))
        sections.append(Section("Parameter uncertainty", paragraphs=((
            "Every controller replayed with ", b.num("ensemble.members", int(df["member"].nunique())),
            " parameter sets drawn from the identification's covariance."),),
            figures=(figs.ensemble_figure(df, name=f"{tag}ensemble.png"),)))
    return sections


def sweep_sections(b: ReportBuilder, folder: Path, result: Mapping[str, Any], prefix: str = "sweep") -> list[Section]:
    import pandas as pd

    rows = list(result.get("rows") or [])
    if not rows:
        raise RecordingError(f"{folder}: the sweep result holds no rows")
    summary = dict(result.get("summary") or {})
    df = pd.DataFrame(rows)
    para = ("Scenario ", str(result.get("scenario") or "?"), ", ", b.num(f"{prefix}.scales", df["scale"].nunique()),
            " scale(s) × ", b.num(f"{prefix}.seeds", df["seed"].nunique()), " seed(s) × ",
            b.num(f"{prefix}.controllers", df["controller"].nunique()), " controller(s), ",
            b.num(f"{prefix}.duration_s", result.get("duration_s"), 0), " s per run. MPC-CBF against MPC: mean MAE "
            "reduction ", b.num(f"{prefix}.mean_mae_reduction_pct", summary.get("mean_mae_reduction_pct"), 2),
            " %, mean "
            "effort increase ", b.num(f"{prefix}.mean_effort_increase_pct", summary.get("mean_effort_increase_pct"), 2),
            " %, MPC-CBF better in ", b.num(f"{prefix}.fraction_cbf_better_pct",
                                             100 * summary["fraction_cbf_better"]
                                             if summary.get("fraction_cbf_better") is not None else None, 0),
            " % of the points.")
    means = df.groupby(["controller", "scale"], sort=False).agg(mae_m=("mae_m", "mean"), effort_n=("effort_n", "mean"),
                                                                relaxed=("relaxed_steps", "sum")).reset_index()
    trows = tuple((str(r.controller), b.num(f"{prefix}.mean.{r.controller}.{r.scale:g}.scale", r.scale, 2),
                   b.num(f"{prefix}.mean.{r.controller}.{r.scale:g}.mae_m", r.mae_m, 4),
                   b.num(f"{prefix}.mean.{r.controller}.{r.scale:g}.effort_n", r.effort_n, 2),
                   b.num(f"{prefix}.mean.{r.controller}.{r.scale:g}.relaxed", int(r.relaxed)))
                  for r in means.itertuples())
    return [Section("Sweep over the disturbance scale", paragraphs=(para,),
                    figures=(figs.sweep_figure(rows, name=f"{prefix}.png"),),
                    tables=(Table("Mean over seeds", ("controller", "scale", "MAE [m]", "effort [N]",
                                                      "relaxed steps"), trows),))]


def reproduce_sections(b: ReportBuilder, folder: Path, result: Mapping[str, Any]) -> list[Section]:
    table = list(result.get("table") or [])
    rows = []
    for i, r in enumerate(table):
        q = str(r.get("quantity"))
        rows.append((q, b.num(f"table.{i}.paper", r.get("paper"), 2),
                     b.num(f"table.{i}.fieldkit", r.get("fieldkit"), 2),
                     str(r.get("unit") or "")))
    sections = [Section("The paper against fieldkit", tables=(Table(
        "Paper (DESIGN §6) and this reproduction", ("quantity", "paper", "fieldkit", "unit"), tuple(rows),
        "Sim single run and sweep of the paper's scenario; stiff NMPC and weighted-QP filter as extra rows."),))]
    single = load_runs(folder / "single", list((result.get("single") or {}).keys()))
    if single:
        sections += run_sections(b, single, prefix="single", t_start_s=float(result.get("t_start_s") or 0.0),
                                 baseline="mpc" if "mpc" in single else None, tag="single_")
    sweep_dir = folder / "sweep"
    if (sweep_dir / "result.json").is_file():
        from fieldkit.io.store import read_result

        sections += sweep_sections(b, sweep_dir, read_result(sweep_dir))
    return sections
