"""Report sections of replay, sweep and reproduce result folders (the result-folder contract of issue 8)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from fieldkit.errors import RecordingError
from fieldkit.inputs import read_parquet
from fieldkit.recording.recording import Recording
from fieldkit.report import figures as figs
from fieldkit.report.document import Cell, ReportBuilder, Section, Table
from fieldkit.report.headline import replay_answer, sweep_answer
from fieldkit.report.recording_report import run_sections

if TYPE_CHECKING:
    import pandas as pd

    from fieldkit.results.types import ReplaySummary, ReproduceSummary, SweepSummary

__all__ = ["replay_sections", "sweep_sections", "reproduce_sections", "load_runs", "load_replay_runs",
           "DISTURBANCE_COLUMNS"]

#: Columns a replay's ``disturbance.parquet`` must hold (the reconstructed τ̂ in the inertial frame).
DISTURBANCE_COLUMNS: tuple[str, ...] = ("X", "Y", "N")


def load_runs(folder: Path, names: list[str] | None = None) -> dict[str, Recording]:
    """The stored recordings ``folder/<name>/`` (all of them, or ``names`` in that order when present)."""
    from fieldkit.recording.store import load_recording

    if not folder.is_dir():
        return {}
    present = sorted(p.name for p in folder.iterdir() if (p / "meta.json").is_file())
    order = [n for n in (names or []) if n in present] + [n for n in present if n not in (names or [])]
    return {n: load_recording(folder / n) for n in order}


def load_replay_runs(folder: Path, result: ReplaySummary) -> tuple[dict[str, Recording], pd.DataFrame | None]:
    """The runs of a replay folder as its report and its ``.rrd`` show them (logged, closure, the
    controllers), and its reconstructed disturbance, checked (row count, numeric X, Y, N) before anything
    plots it (None without one)."""
    runs = load_runs(folder / "runs", ["logged", "closure", *list(result.controllers or [])])
    dist_file = folder / "disturbance.parquet"
    dist = read_parquet(dist_file, "disturbance table", DISTURBANCE_COLUMNS, numeric=True) \
        if dist_file.is_file() else None
    return runs, dist


def _run_metric_rows(b: ReportBuilder, result: ReplaySummary) -> Table | None:
    runs = result.runs or {}
    keys = ("mae_m", "effort_n", "samples", "rate_hz")
    if not runs or not all(isinstance(m, Mapping) for m in runs.values()):
        return None
    rows: tuple[tuple[Cell, ...], ...] = tuple(
        (name, *[b.num(f"result.runs.{name}.{k}", m.get(k), 4 if k == "mae_m" else 2) for k in keys])
        for name, m in runs.items())
    return Table("Metrics as computed by the replay", ("run", "MAE [m]", "effort [N]", "N", "rate [Hz]"), rows,
                 f"Window t ≥ {float(result.t_start_s or 0):g} s.")


def _provenance(b: ReportBuilder, result: ReplaySummary, mode: str) -> Section:
    """Where the replay came from: the recording, the logged controller, the parameters, the ensemble."""
    head: list[Cell] = ["Replay of ", str(result.source or "?"), " (", mode, "), logged controller ",
                        str(result.logged_controller or "unknown"), ", parameters ",
                        str(result.params or "the paper's"),
                        f", ensemble of {result.ensemble} parameter draws" if result.ensemble else "", "."]
    if result.stand_in:
        head += [" Stand-in replay: the runs were re-simulated under the recording's own generated disturbance "
                 "(seed known), not under a disturbance reconstructed from the log."]
    paras: list[tuple[Cell, ...]] = [tuple(head)]
    rms = result.disturbance_rms_error
    if isinstance(rms, Mapping) and rms:
        paras.append(("Reconstructed disturbance against the truth (simulated recording): RMS error ",
                      *[x for i, (k, v) in enumerate(rms.items())
                        for x in ((", " if i else ""), f"{k} ", b.num(f"disturbance_rms_error.{k}", v, 3))], "."))
    return Section("Provenance", paragraphs=tuple(paras), role="provenance")


#: How the report names the frame of a replay's disturbance (its reconstruction, stored in the inertial frame).
REPLAY_DISTURBANCE_FRAME = "inertial frame (reconstructed τ̂ from the log)"


def replay_sections(b: ReportBuilder, folder: Path, result: ReplaySummary, tag: str = "",
                    drawn: Mapping[str, Callable[[], figs.Figure | None]] | None = None,
                    loaded: tuple[dict[str, Recording], pd.DataFrame | None] | None = None) -> list[Section]:
    """The replay's headline, provenance and run sections (open loop: its command differences instead);
    ``drawn`` gives the thrust and disturbance figures when they are drawn elsewhere (see
    :func:`~fieldkit.report.recording_report.run_sections`); ``loaded`` is :func:`load_replay_runs` of the
    folder when the caller has read it already."""
    t_start = float(result.t_start_s or 0.0)
    runs, dist = loaded if loaded is not None else load_replay_runs(folder, result)
    if not runs:
        raise RecordingError(f"{folder} holds no stored runs (runs/<name>/): it is not a complete replay result")
    mode = str(result.mode or "closed-loop")
    sections = [_provenance(b, result, mode)]
    if mode == "open-loop":
        rows: list[tuple[Cell, ...]] = []
        for name, m in (result.runs or {}).items():
            diff_n = list(m.get("rms_diff_n") or [None] * 4)
            rows.append((name, *[b.num(f"result.runs.{name}.rms_diff_n.f{i + 1}", v, 3)
                                 for i, v in enumerate(diff_n)],
                         b.num(f"result.runs.{name}.effort_n", m.get("effort_n"), 2),
                         b.num(f"result.runs.{name}.logged_effort_n", m.get("logged_effort_n"), 2)))
        commands = {n: r.table("thrust") for n, r in runs.items() if n != "logged"}
        figures: tuple[figs.Figure, ...] = ()
        if "logged" in runs and commands:
            figures = (figs.openloop_figure(runs["logged"].table("thrust"), commands, name=f"{tag}openloop.png"),)
        sections.append(Section("Answer: commands at the logged states (open loop)", paragraphs=((
            "Question: at the states the boat was in, how far would each controller's commands have been from the "
            "logged ones? (Open loop: no closure error, the states are the log's.)",),), tables=(Table(
            "RMS difference to the logged commands", ("controller", "f1 [N]", "f2 [N]", "f3 [N]", "f4 [N]",
                                                      "effort [N]", "logged effort [N]"), tuple(rows)),),
            figures=figures, role="answer"))
        return sections
    ens_figs: tuple[figs.Figure, ...] = ()
    ens = folder / "ensemble.parquet"
    members = None
    if ens.is_file():
        df = read_parquet(ens, "ensemble table", ("member",))
        members = int(df["member"].nunique())
        baseline = str(result.logged_controller or "closure")
        if baseline not in set(df["controller"]):
            baseline = "closure"
        ens_figs = (figs.ensemble_figure(df, name=f"{tag}ensemble.png", baseline=baseline,
                                         differences=result.differences or {}),)
    answer = replay_answer(b, result, ens_figs)
    if members is not None:
        answer = Section(answer.title, answer.paragraphs + ((
            "Bands: every controller replayed with ", b.num("ensemble.members", members),
            " parameter sets drawn from the identification's covariance (figure: one dot per member)."),),
            answer.tables, answer.figures, role="answer")
    sections.insert(0, answer)
    metrics = _run_metric_rows(b, result)
    runs_s = run_sections(b, runs, prefix="runs", t_start_s=t_start,
                          baselines=tuple(n for n in ("closure", "logged") if n in runs), disturbance=dist,
                          disturbance_frame=REPLAY_DISTURBANCE_FRAME, tag=tag, drawn=drawn)
    if metrics is not None:
        runs_s = [Section(s.title, s.paragraphs, s.tables + (metrics,), s.figures, s.items, s.role)
                  if s.role == "errors" else s for s in runs_s]
    return sections + runs_s


def sweep_sections(b: ReportBuilder, folder: Path, result: SweepSummary, prefix: str = "sweep",
                   answer: bool = True) -> list[Section]:
    """The sweep's figure and table and, with ``answer``, its headline block (a sweep on its own)."""
    import pandas as pd

    rows = list(result.rows or [])
    if not rows:
        raise RecordingError(f"{folder}: the sweep result holds no rows")
    for i, row in enumerate(rows):
        if not isinstance(row, dict) or not all(k in row for k in ("scale", "seed", "controller")):
            raise RecordingError(f"{folder}: row {i} of the sweep result is not a run (an object with scale, seed "
                                 "and controller); rerun the sweep to rewrite its result.json")
    summary = dict(result.summary or {})
    df = pd.DataFrame(rows)
    para: tuple[Cell, ...] = ("Scenario ", str(result.scenario or "?"), ", ",
                              b.num(f"{prefix}.scales", df["scale"].nunique()),
            " scale(s) × ", b.num(f"{prefix}.seeds", df["seed"].nunique()), " seed(s) × ",
            b.num(f"{prefix}.controllers", df["controller"].nunique()), " controller(s), ",
            b.num(f"{prefix}.duration_s", result.duration_s, 0), " s per run. MPC-CBF against MPC: mean MAE "
            "reduction ", b.num(f"{prefix}.mean_mae_reduction_pct", summary.get("mean_mae_reduction_pct"), 2),
            " %, mean "
            "effort increase ", b.num(f"{prefix}.mean_effort_increase_pct", summary.get("mean_effort_increase_pct"), 2),
            " %, MPC-CBF better in ", b.num(f"{prefix}.fraction_cbf_better_pct",
                                             100 * summary["fraction_cbf_better"]
                                             if summary.get("fraction_cbf_better") is not None else None, 0),
            " % of the points.")
    if summary.get("sign_test_p") is not None:
        para += (" Lower MAE in ", b.num(f"{prefix}.better", int(summary["better"])), " of ",
                 b.num(f"{prefix}.pairs", int(summary["pairs"])), " independent (scale, seed) pairs (two-sided sign "
                 f"test p = {summary['sign_test_p']:.2g}).")
    means = df.groupby(["controller", "scale"], sort=False).agg(mae_m=("mae_m", "mean"), effort_n=("effort_n", "mean"),
                                                                relaxed=("relaxed_steps", "sum")).reset_index()
    trows = tuple((str(r.controller), b.num(f"{prefix}.mean.{r.controller}.{r.scale:g}.scale", r.scale, 2),
                   b.num(f"{prefix}.mean.{r.controller}.{r.scale:g}.mae_m", r.mae_m, 4),
                   b.num(f"{prefix}.mean.{r.controller}.{r.scale:g}.effort_n", r.effort_n, 2),
                   b.num(f"{prefix}.mean.{r.controller}.{r.scale:g}.relaxed", int(r.relaxed)))
                  for r in means.itertuples())
    study = Section("Sweep over the disturbance scale", paragraphs=(para,),
                    figures=(figs.sweep_figure(rows, name=f"{prefix}.png"),),
                    tables=(Table("Mean over seeds", ("controller", "scale", "MAE [m]", "effort [N]",
                                                      "relaxed steps"), trows),), role="study")
    return [study] if not answer else [sweep_answer(b, result, prefix), study]


def reproduce_sections(b: ReportBuilder, folder: Path, result: ReproduceSummary) -> list[Section]:
    """The reproduction's table beside the paper's numbers, its single runs and its sweep."""
    table = list(result.table or [])
    rows = []
    for i, r in enumerate(table):
        q = str(r.get("quantity"))
        value = r.get("fieldkit")
        ours: Cell = b.num(f"table.{i}.fieldkit", value, 2)
        if value is not None and "p-value" in q:  # small p-values in significant digits, not as 0.00
            ours = f"{value:.2g}"
        elif value is not None and str(r.get("unit") or "").startswith("of "):  # a count of pairs
            ours = b.num(f"table.{i}.count", int(value))
        rows.append((q, b.num(f"table.{i}.paper", r.get("paper"), 2), ours,
                     b.num(f"table.{i}.min", r.get("min"), 2), b.num(f"table.{i}.max", r.get("max"), 2),
                     str(r.get("unit") or "")))
    seeds = (result.single_settings or {}).get("seeds") or []
    sections = [Section("Answer", paragraphs=(
        ("Question: does fieldkit reproduce the paper's simulation study — its single run and its sweep of MPC "
         "against MPC-CBF (DESIGN §6)?",),
        ("Answer: the paper's numbers and fieldkit's, side by side (MPC-CBF vs MPC in the same simulated water), "
         "with fieldkit's range over the seeds.",),
        ("Closure error: not applicable — a simulation, there is no log to close on.",),
        ("What limits trust: the reproduction uses the paper's model and scenario; it checks fieldkit's controllers "
         "and metrics, not any real boat.",)), tables=(Table(
        "Paper (DESIGN §6) and this reproduction", ("quantity", "paper", "fieldkit", "min over seeds",
                                                    "max over seeds", "unit"), tuple(rows),
        f"Sim single runs and sweep of the paper's scenario over {len(seeds) or 1} seed(s): fieldkit is the mean "
        "over the seeds (single runs) or over every (scale, seed) pair (sweep), min and max its range over the "
        "seeds; every (scale, seed) is an independent realisation. Stiff NMPC and weighted-QP filter as extra "
        "rows."),), role="answer")]
    single = load_runs(folder / "single", list((result.single or {}).keys()))
    if single:
        sections += run_sections(b, single, prefix="single", t_start_s=float(result.t_start_s or 0.0),
                                 baselines=("mpc",) if "mpc" in single else (), tag="single_")
    sweep_dir = folder / "sweep"
    if (sweep_dir / "result.json").is_file():
        from fieldkit.results.types import SweepSummary

        sections += sweep_sections(b, sweep_dir, SweepSummary.load(sweep_dir), answer=False)
    return sections
