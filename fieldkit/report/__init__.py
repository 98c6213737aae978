"""Reports of fieldkit results: one HTML page, the same as Markdown with figure files, and JSON.

:func:`build_report` recognises what a path holds — an ``import`` folder, an
identification (a parameter TOML with ``[sysid]``), or a result folder whose
``result.json`` says ``replay``, ``sweep``, ``reproduce`` or ``demo`` — and
returns a :class:`LoadedResult` (the report plus the runs it shows);
:func:`render_report` writes the report folder and, optionally, the ``.rrd``.
Only this package imports matplotlib, lazily.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fieldkit.errors import ConfigError, RecordingError
from fieldkit.report.document import FIGURE_FORMATS, Figure, Number, Report, ReportBuilder, Section, Table

if TYPE_CHECKING:
    import pandas as pd

    from fieldkit.results.types import DemoSummary

__all__ = ["build_report", "render_report", "write_report", "write_result_rrd", "LoadedResult", "ReportFiles",
           "Report", "Section", "Table", "Figure", "Number", "ReportBuilder", "FIGURE_FORMATS"]


@dataclass(frozen=True)
class LoadedResult:
    """A result as the report sees it: its kind, the report, and the runs to put in a Rerun recording."""

    kind: str
    report: Report
    runs: dict[str, Any] = field(default_factory=dict)
    disturbance: Any = None


@dataclass(frozen=True)
class ReportFiles:
    """What :func:`render_report` wrote."""

    kind: str
    folder: Path
    html: Path
    markdown: Path
    json: Path
    figures: tuple[Path, ...]
    rrd: Path | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "folder": str(self.folder), "html": str(self.html), "markdown": str(self.markdown),
                "json": str(self.json), "figures": [str(p) for p in self.figures],
                "rrd": None if self.rrd is None else str(self.rrd)}


def _titles(kind: str, source: str) -> str:
    return {"import": "Recording", "identify": "System identification", "replay": "Counterfactual replay",
            "sweep": "Disturbance sweep", "reproduce": "Reproduction of the paper",
            "demo": "The day after the trial"}.get(kind, kind) + f": {Path(source).name}"


def build_report(path: str | Path, recording: Any = None, t_start_s: float | None = None,
                 label: str | None = None, executor: Any = None) -> LoadedResult:
    """The report of the result at ``path``.

    Args:
        path: An import folder, a parameter TOML written by identify, or a result folder with ``result.json``.
        recording: For an identification (or a demo's), the recording it was fitted on (a ``Recording``), to
            add the validation simulation and residuals.
        t_start_s: Start of the metrics window (default: the result's, else the paper's field window 15 s).
        label: How the report names the result (default: ``path``), e.g. its final place when it is
            rendered from a folder that is still being built.
        executor: For a demo folder, an executor whose workers draw the replay's thrust figure and the
            identification's figures (as PNG) while this process draws the rest
            (:mod:`fieldkit.study.beside`); None draws everything here.

    Raises:
        RecordingError: the path holds nothing fieldkit can report on, or its ``result.json`` /
            ``audit.json`` holds a field of the wrong type or shape (a file changed by hand or by
            another program): one line naming the folder, never an internal error.
    """
    try:
        return _build_report(path, recording, t_start_s, label, executor)
    except (TypeError, ValueError, KeyError, AttributeError, IndexError) as err:
        detail = str(err).splitlines()[0][:160] if str(err) else ""
        raise RecordingError(f"{path}: a field of its result.json or audit.json has the wrong type or shape "
                             f"({type(err).__name__}: {detail}); was it changed after fieldkit wrote it? Rerun the "
                             "command that made it") from err


def _build_report(path: str | Path, recording: Any = None, t_start_s: float | None = None,
                  label: str | None = None, executor: Any = None) -> LoadedResult:
    """:func:`build_report` without the translation of shape errors."""
    from fieldkit.atomic.temporaries import recover_hidden
    from fieldkit.report import recording_report as rr_
    from fieldkit.report import result_report as res_

    path = Path(path)
    recover_hidden(path)  # a result a killed swap left hidden is put back first
    if not path.exists():
        raise RecordingError(f"{path} does not exist")
    window = rr_.FIELD_WINDOW_S if t_start_s is None else float(t_start_s)
    if path.is_file():
        if path.suffix != ".toml":
            raise RecordingError(f"{path} is not a fieldkit result: give a result folder or the parameter TOML "
                                 "written by identify" + _make_a_result(path))
        from fieldkit.config import read_toml

        table = read_toml(path, "parameter file")
        if "sysid" not in table:
            raise RecordingError(f"{path} has no [sysid] table: it is not a parameter file written by identify")
        name = label or str(path)
        b = ReportBuilder(_titles("identify", name), "identify", name)
        for s in rr_.identify_sections(b, path, table, recording):
            b.add(s)
        return LoadedResult("identify", b.build(), {"logged": recording} if recording is not None else {})
    if not (path / "result.json").is_file() and not (path / "audit.json").is_file():
        raise RecordingError(f"{path} is not a fieldkit result folder (no result.json, and no audit.json of an "
                             "import)" + _make_a_result(path))
    from fieldkit.results import types as rt

    typed = rt.load_result(path)
    kind = typed.KIND
    result = typed.to_json() if (path / "result.json").is_file() else {}
    name = label or str(path)
    b = ReportBuilder(_titles(kind, name), kind, name)
    b.data["result"] = result
    runs: dict[str, Any] = {}
    disturbance = None
    match typed:
        case rt.ImportSummary():
            sections, rec = rr_.import_sections(b, path, window)
            runs = {"logged": rec}
            disturbance = rec.table("disturbance")[["X", "Y", "N"]] if rec.has("disturbance") else None
        case rt.ReplaySummary():
            runs, disturbance = res_.load_replay_runs(path, typed)
            sections = res_.replay_sections(b, path, typed, loaded=(runs, disturbance))
        case rt.SweepSummary():
            sections = res_.sweep_sections(b, path, typed)
        case rt.ReproduceSummary():
            sections = res_.reproduce_sections(b, path, typed)
            runs = res_.load_runs(path / "single", list((typed.single or {}).keys()))
        case rt.IdentifySummary():  # a folder holding the parameter file identify wrote
            from fieldkit.results.files import result_path

            toml = result_path(path, typed.params or "params.toml", "its parameter file")
            if not toml.is_file():
                raise RecordingError(f"{path}: the identify result names no parameter file that exists ({toml})")
            return _build_report(toml, recording, t_start_s)
        case rt.DemoSummary():
            sections, runs, disturbance = _demo_sections(b, path, typed, window, recording, executor)
        case _:
            raise RecordingError(f"{path}: fieldkit cannot report on a {kind!r} result yet")
    for s in sections:
        b.add(s)
    return LoadedResult(kind, b.build(), runs, disturbance)


def _is_raw_recording(path: Path) -> bool:
    """Whether ``path`` looks like a recording (a ROS1 bag, an MCAP, a rosbag2 folder), not a result."""
    if path.is_file():
        return path.suffix.lower() in (".bag", ".mcap", ".db3") or path.name.endswith(".bag.active")
    return (path / "metadata.yaml").is_file() or any(path.glob("*.mcap")) or any(path.glob("*.bag"))


def _make_a_result(path: Path) -> str:
    """For a raw recording given to ``report``: the commands that make a result of it."""
    if not _is_raw_recording(path):
        return ""
    out = f"{path.name.split('.')[0] or 'run'}_import"
    return (f"; it looks like a recording: make a result first, e.g. `fieldkit import {path} --out {out}` then "
            f"`fieldkit report {out} --out report`, or `fieldkit replay {path} --out replay` then "
            "`fieldkit report replay --out report`")


def _demo_sections(b: ReportBuilder, path: Path, result: DemoSummary, window: float, fitted_on: Any = None,
                   executor: Any = None) -> tuple[list[Section], dict[str, Any], pd.DataFrame | None]:
    """A demo folder in the day-after order: the replay's answer and runs, then the import's audit, the
    identification and what was done (the sections are sorted by role when the report is built).

    ``fitted_on`` is the recording the identification was fitted on, when the caller has it open (the demo
    does); otherwise it is read again from the path the result names. With an ``executor`` whose workers
    are other processes (:mod:`fieldkit.study.beside`), the replay's thrust figure and the identification's
    figures are drawn there (from the files the result names) while this process draws the rest."""
    from fieldkit.report import recording_report as rr_
    from fieldkit.results.files import result_path
    from fieldkit.study.beside import Beside, runs_elsewhere

    parts = {k: result_path(path, v, f"its {k} part") for k, v in dict(result.parts or {}).items()}
    if not {"import", "identify", "replay"} & set(parts):  # else an empty report with exit 0
        raise RecordingError(f"{path}: the demo result names none of its parts (import, identify, replay); was "
                             "result.json changed after fieldkit wrote it? Rerun fieldkit demo")
    sections: list[Section] = []
    runs: dict[str, Any] = {}
    disturbance = None
    done: list[tuple[Any, ...]] = [(f"{k}: ", str(v.relative_to(path))) for k, v in parts.items()]
    fitted = result.identify_recording
    fitted_path = fitted if fitted and Path(fitted).exists() else None
    identify_figures = late = None
    if runs_elsewhere(executor):  # handed over in the order this process needs them
        if "replay" in parts:
            # the thrust figure only: with the disturbance's too, this process would wait for the helper
            late = Beside(executor, _run_figures, [(parts["replay"], "replay_", ("thrust",))])
        if "identify" in parts and fitted_path is not None:
            # the recording this process has open goes along (pickled in a millisecond, opened in 0.2-0.5 s)
            identify_figures = Beside(executor, _identify_figures,
                                      [(parts["identify"], fitted_path if fitted_on is None else fitted_on)])
    if "import" in parts:
        s, rec = rr_.import_sections(b, parts["import"], window, tag="import_", runs=not parts.get("replay"),
                                     audit_role="audit")
        sections += s
    replay: list[Section] = []
    if "replay" in parts:  # into a builder of its own: its numbers join the report's after the identification's
        from fieldkit.report import result_report as res_
        from fieldkit.results.types import ReplaySummary

        folder = parts["replay"]
        sub = ReportBuilder("", "replay", str(folder))
        replay_result = ReplaySummary.load(folder)
        runs, disturbance = res_.load_replay_runs(folder, replay_result)
        replay = res_.replay_sections(sub, folder, replay_result, tag="replay_", loaded=(runs, disturbance),
                                      drawn=None if late is None else {"thrust": lambda: late.result()[0]["thrust"]})
    if "identify" in parts:
        from fieldkit.config import read_toml

        if fitted_on is None and fitted_path is not None:
            from fieldkit.io import open_recording

            fitted_on = open_recording([fitted_path])
        sections += rr_.identify_sections(b, parts["identify"], read_toml(parts["identify"], "parameter file"),
                                          fitted_on, None if identify_figures is None else identify_figures.result()[0])
    if "replay" in parts:
        for k, v in sub.numbers.items():
            b.num(f"replay.{k}", v)
        for s_ in replay:
            s_ = Section(s_.title, _prefixed(s_.paragraphs), _prefixed_tables(s_.tables), s_.figures,
                         _prefixed(s_.items), s_.role)
            if s_.role == "provenance":
                s_ = Section(s_.title, s_.paragraphs, s_.tables, s_.figures, tuple(done) + s_.items, s_.role)
                done = []
            sections.append(s_)
    if done:
        sections.append(Section("Provenance", items=tuple(done), role="provenance"))
    return sections, runs, disturbance


def _identify_figures(task: tuple[Path, Any]) -> tuple[tuple, tuple]:
    """A helper's task: :func:`~fieldkit.report.recording_report.identify_figures` of a parameter file and the
    recording it was fitted on (a ``Recording``, or its path), as PNG (a figure drawn elsewhere is not drawn
    again as SVG or PDF)."""
    from dataclasses import replace

    from fieldkit.config import read_toml
    from fieldkit.io import open_recording
    from fieldkit.recording.recording import Recording
    from fieldkit.report.recording_report import identify_figures

    toml, recording = task
    if not isinstance(recording, Recording):
        recording = open_recording([recording])
    drawn = identify_figures(read_toml(toml, "parameter file"), recording)
    return tuple(tuple(replace(f, render=None) for f in group) for group in drawn)  # type: ignore[return-value]


def _run_figures(task: tuple[Path, str, tuple[str, ...]]) -> dict[str, Any]:
    """A helper's task: figures of a replay folder's runs (the roles asked for, PNG only), as its report
    draws them (:func:`~fieldkit.report.recording_report.run_figures`)."""
    from dataclasses import replace

    from fieldkit.report.recording_report import run_figures
    from fieldkit.report.result_report import REPLAY_DISTURBANCE_FRAME, load_replay_runs
    from fieldkit.results.types import ReplaySummary

    folder, tag, roles = task
    runs, disturbance = load_replay_runs(folder, ReplaySummary.load(folder))
    drawn = run_figures(runs, disturbance, REPLAY_DISTURBANCE_FRAME, tag, roles)
    return {role: None if f is None else replace(f, render=None) for role, f in drawn.items()}


def _prefix_cell(c: Any) -> Any:
    return Number(f"replay.{c.key}", c.value, c.digits, c.unit, c.signed) if isinstance(c, Number) else c


def _prefixed(rows: tuple) -> tuple:
    return tuple(tuple(_prefix_cell(c) for c in r) for r in rows)


def _prefixed_tables(tables: tuple) -> tuple:
    """``tables`` with every number's key under ``replay.``."""
    return tuple(Table(t.title, t.columns, _prefixed(t.rows), t.note) for t in tables)


def write_report(report: Report, out: str | Path, figures: tuple[str, ...] = ("png",)) -> Path:
    """Write ``report`` into the folder ``out`` (see :mod:`fieldkit.report.render`)."""
    from fieldkit.report.render import write_report as _write

    return _write(report, out, figures)


def render_report(path: str | Path, out: str | Path, rrd: str | Path | None = None, recording: Any = None,
                  t_start_s: float | None = None, label: str | None = None, figures: tuple[str, ...] = ("png",),
                  command: str | None = None, executor: Any = None) -> ReportFiles:
    """Report the result at ``path`` into the folder ``out`` and, with ``rrd``, write a Rerun recording of its runs.

    ``label`` names the result in the report instead of ``path`` (see :func:`build_report`); ``figures``
    are the file formats of the figures (``png``, ``svg``, ``pdf``); ``command`` is kept in the ``.rrd``'s
    properties as the command that made it; ``executor`` (a PNG-only report of a demo folder) draws the
    thrust and identification figures in its workers (see :func:`build_report`).
    """
    beside = executor if tuple(dict.fromkeys(figures)) == ("png",) else None
    loaded = build_report(path, recording, t_start_s, label, beside)
    rrd_path = None
    if rrd is not None:
        rrd_path = _write_rrd(loaded.kind, loaded.runs, loaded.disturbance, rrd, command)
    folder = write_report(loaded.report, out, figures)
    formats = tuple(dict.fromkeys(("png", *figures)))
    names = [f.name if fmt == "png" else f"{f.stem}.{fmt}" for f in loaded.report.figures for fmt in formats]
    return ReportFiles(loaded.kind, folder, folder / "report.html", folder / "report.md", folder / "report.json",
                       tuple(folder / "figures" / n for n in names), rrd_path)


def write_result_rrd(path: str | Path, rrd: str | Path, command: str | None = None) -> Path:
    """The ``.rrd`` :func:`render_report` writes for the result at ``path``, without its pages.

    A replay folder, or a demo folder with a replay, has its runs read straight from their files (no figure
    is drawn), so another process can write the ``.rrd`` while this one draws the pages
    (:func:`fieldkit.demo.run_demo`); any other result is reported first.

    Raises:
        ConfigError: the result holds no trajectories.
    """
    from fieldkit.results import types as rt
    from fieldkit.results.files import result_path

    path = Path(path)
    typed = rt.load_result(path) if (path / "result.json").is_file() else None
    folder = None
    if isinstance(typed, rt.ReplaySummary):
        folder, replay_result = path, typed
    elif isinstance(typed, rt.DemoSummary) and "replay" in dict(typed.parts or {}):
        folder = result_path(path, dict(typed.parts or {})["replay"], "its replay part")
        replay_result = rt.ReplaySummary.load(folder)
    if folder is None or typed is None:
        loaded = build_report(path)
        return _write_rrd(loaded.kind, loaded.runs, loaded.disturbance, rrd, command)
    from fieldkit.report.result_report import load_replay_runs

    runs, disturbance = load_replay_runs(folder, replay_result)
    return _write_rrd(typed.KIND, runs, disturbance, rrd, command)


def _write_rrd(kind: str, runs: dict[str, Any], disturbance: Any, rrd: str | Path, command: str | None) -> Path:
    """The ``.rrd`` of a result's runs (a ConfigError for a result without any)."""
    if not runs:
        raise ConfigError(f"a {kind} result holds no trajectories to put in a Rerun recording")
    from fieldkit.viz import write_rrd

    frame = "body frame (logged)" if kind == "import" else "inertial frame"
    return write_rrd(rrd, runs, disturbance=disturbance, command=command, disturbance_frame=frame)
