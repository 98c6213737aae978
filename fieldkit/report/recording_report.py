"""Report sections of one recording (an import folder) and of an identification (a params TOML)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from fieldkit.errors import RecordingError
from fieldkit.recording.recording import Recording
from fieldkit.report import figures as figs
from fieldkit.report.document import Cell, ReportBuilder, Section, Table

__all__ = ["read_import_dir", "import_sections", "identify_sections", "identify_figures", "run_sections",
           "run_figures", "RUN_FIGURES", "metrics_table",
           "audit_section", "SEVERITY_ORDER", "FIELD_WINDOW_S", "VS_LABELS"]

SEVERITY_ORDER = {"error": 0, "warning": 1, "info": 2}
#: Start of the window the paper's field numbers use (DESIGN §6).
FIELD_WINDOW_S = 15.0


def read_import_dir(path: Path) -> tuple[Recording, dict[str, Any]]:
    """The recording and audit of a ``fieldkit import`` folder (role parquets + audit.json)."""
    from fieldkit.io.export import read_import

    return read_import(path)


#: How a baseline run is named in a column header: the counterfactual's "vs" is the closure replay.
VS_LABELS = {"closure": "vs closure replay", "logged": "vs log"}


def metrics_table(b: ReportBuilder, prefix: str, runs: Mapping[str, Recording], t_start_s: float,
                  title: str, c: float = 0.2, baselines: tuple[str, ...] = ()) -> Table | None:
    """One row per run with the metrics over ``t ≥ t_start_s`` and, per baseline, the % change against it
    (keys ``<run>.mae_pct_vs_<baseline>``; columns "MAE vs closure replay [%]", "MAE vs log [%]" ...)."""
    from fieldkit.metrics import pct_change, run_metrics

    rows: list[tuple[Cell, ...]] = []
    computed = {}
    for name, rec in runs.items():
        if not (rec.has("reference") and rec.has("thrust")):
            continue
        try:
            m = run_metrics(rec, t_start_s, c=c)
        except RecordingError:
            continue
        computed[name] = m
    if not computed:
        return None
    bases = {name: computed[name] for name in baselines if name in computed}
    for name, m in computed.items():
        k = f"{prefix}.{name}"
        row: list[Cell] = [name, b.num(f"{k}.mae_m", m.mae_m, 4), b.num(f"{k}.rmse_m", m.rmse_m, 4),
                           b.num(f"{k}.max_error_m", m.max_error_m, 3), b.num(f"{k}.effort_n", m.effort_n, 2),
                           b.num(f"{k}.time_outside_tube_s", m.time_outside_tube_s, 1),
                           b.num(f"{k}.saturation_time_s", m.saturation_time_s, 1),
                           b.num(f"{k}.samples", m.samples), b.num(f"{k}.rate_hz", m.rate_hz, 1)]
        for bname, base in bases.items():
            row += [None if name == bname else b.num(f"{k}.mae_pct_vs_{bname}", pct_change(m.mae_m, base.mae_m), 1,
                                                     signed=True),
                    None if name == bname else b.num(f"{k}.effort_pct_vs_{bname}",
                                                     pct_change(m.effort_n, base.effort_n), 1, signed=True)]
        rows.append(tuple(row))
    cols = ["run", "MAE [m]", "RMSE [m]", "max error [m]", "effort [N]", f"outside tube c={c:g} m [s]",
            "saturated [s]", "N", "rate [Hz]"]
    for bname in bases:
        vs = VS_LABELS.get(bname, f"vs {bname}")
        cols += [f"MAE {vs} [%]", f"effort {vs} [%]"]
    first = next(iter(computed.values()))
    note = (f"Window t ≥ {t_start_s:g} s ({first.duration_s:.1f} s, N = {first.samples} samples at "
            f"{first.rate_hz:.3g} Hz). MAE and effort as in the paper (DESIGN §6); the effort grows with √N.")
    return Table(title, tuple(cols), tuple(rows), note)


def topic_frames(paths: list[str], topics: list[str]) -> dict[str, str]:
    """The header frame ids (and Odometry child frames) of each topic, read from the recording if it is there.

    The audit does not keep them; a user checking a mapping wants to see them
    (``map`` → ``base_link``). Unreadable or missing recordings give no frames.
    """
    import numpy as np

    from fieldkit.errors import FieldkitError

    if not paths or not all(Path(p).exists() for p in paths):
        return {}
    try:
        from fieldkit.io.decode import decode_valid
        from fieldkit.io.readers import open_raw

        src = open_raw([str(p) for p in paths])
        raw = src.read(list(topics))
    except (FieldkitError, OSError):
        return {}
    out = {}
    for topic, data in raw.items():
        try:
            cols = decode_valid(data).columns
        except (FieldkitError, ValueError, KeyError):
            continue
        names = []
        for key in ("header.frame_id", "child_frame_id"):
            if key in cols:
                names.append(", ".join(str(v) for v in list(dict.fromkeys(np.asarray(cols[key]).tolist()))[:3]))
        if names:
            out[topic] = " → ".join(names)
    return out


def audit_section(b: ReportBuilder, audit: Mapping[str, Any], title: str = "Recording audit") -> Section:
    """Topics with their rates and frames, and the findings worst first."""
    topics = audit.get("topics") or []
    frames = topic_frames(list(audit.get("paths") or []), [str(t.get("topic")) for t in topics])
    trows = tuple((str(t.get("topic")), str(t.get("msgtype")), b.num(f"audit.{t.get('topic')}.count", t.get("count")),
                   b.num(f"audit.{t.get('topic')}.rate_hz", t.get("rate_hz"), 2),
                   b.num(f"audit.{t.get('topic')}.gaps", t.get("gaps")),
                   b.num(f"audit.{t.get('topic')}.dropouts", t.get("dropouts")),
                   frames.get(str(t.get("topic")), "")) for t in topics)
    findings = sorted(audit.get("findings") or [], key=lambda f: SEVERITY_ORDER.get(f.get("severity"), 3))
    frows = tuple((str(f.get("severity")), str(f.get("kind")), str(f.get("topic") or ""), str(f.get("detail")))
                  for f in findings)
    counts = {s: sum(f.get("severity") == s for f in findings) for s in ("error", "warning", "info")}
    para = ("Findings: ", b.num("audit.errors", counts["error"]), " error(s), ",
            b.num("audit.warnings", counts["warning"]), " warning(s), ", b.num("audit.infos", counts["info"]),
            " info. Format ", str(audit.get("format") or "?"), ", ",
            b.num("audit.duration_s", audit.get("duration_s"), 1),
            " s, ", b.num("audit.message_count", audit.get("message_count")), " messages.")
    tables = [Table("Findings, worst first", ("severity", "kind", "topic", "detail"), frows)]
    if trows:
        tables.insert(0, Table("Topics", ("topic", "type", "messages", "rate [Hz]", "gaps", "dropouts", "frames"),
                               trows))
    caps = [c for c in audit.get("capabilities") or [] if isinstance(c, Mapping)]
    if caps:  # an import's table of what the recording can answer (fieldkit.io.capability)
        tables.append(Table("What this recording can answer", ("analysis", "", "uses / why not, and the fix"),
                            tuple((str(c.get("name")), "yes" if c.get("ok") is True else "no",
                                   str(c.get("detail") or "") + (f"; {c['fix']}" if c.get("fix") else ""))
                                  for c in caps)))
    return Section(title, paragraphs=(para,), tables=tuple(tables), role="audit")


def run_sections(b: ReportBuilder, runs: Mapping[str, Recording], *, prefix: str, t_start_s: float,
                 c: float = 0.2, baselines: tuple[str, ...] = (), disturbance: Any = None,
                 disturbance_frame: str = "inertial frame", lead: tuple[Cell, ...] | None = None,
                 tag: str = "", drawn: Mapping[str, Callable[[], figs.Figure | None]] | None = None
                 ) -> list[Section]:
    """Trajectories (the chart with the tube), errors (metrics and error over time), thrust per run and the
    disturbance; sections without data are left out. ``drawn`` maps ``"thrust"`` or ``"disturbance"`` to a
    function giving that figure when it is drawn elsewhere (:func:`run_figures` of the same arguments, e.g.
    in another process); it is asked for after this process drew the others."""
    sections = [Section("Trajectories", paragraphs=(lead,) if lead else (),
                        figures=(figs.trajectory_figure(runs, c, name=f"{tag}trajectory.png"),), role="trajectories")]
    tables = []
    windows = sorted({0.0, float(t_start_s)})
    for w in windows:
        t = metrics_table(b, f"{prefix}.t{w:g}", runs, w, f"Tracking, t ≥ {w:g} s", c, baselines)
        if t is not None:
            tables.append(t)
    if tables or any(r.has("reference") for r in runs.values()):
        sections.append(Section("Errors", tables=tuple(tables),
                                figures=(figs.error_figure(runs, t_start_s, name=f"{tag}error.png"),), role="errors"))
    drawn = dict(drawn or {})
    late = run_figures(runs, disturbance, disturbance_frame, tag, tuple(r for r in RUN_FIGURES if r not in drawn))
    late.update({role: get() for role, get in drawn.items()})
    for title, role in (("Thrust", "thrust"), ("Disturbance", "disturbance")):
        fig = late.get(role)
        if fig is not None:
            sections.append(Section(title, figures=(fig,), role=role))
    return sections


#: The figures of :func:`run_sections` another process can draw (:func:`run_figures`).
RUN_FIGURES = ("thrust", "disturbance")


def run_figures(runs: Mapping[str, Recording], disturbance: Any = None, disturbance_frame: str = "inertial frame",
                tag: str = "", roles: tuple[str, ...] = RUN_FIGURES) -> dict[str, figs.Figure | None]:
    """The thrust and/or disturbance figures of :func:`run_sections` (``roles``; None where there is no
    data): the thrust with the bounds of the first run's parameters."""
    out: dict[str, figs.Figure | None] = {}
    if "thrust" in roles:
        out["thrust"] = None
        if any(r.has("thrust") for r in runs.values()):
            f_max = next((float(dict(r.meta.get("params") or {}).get("f_max", 6.0)) for r in runs.values()), 6.0)
            out["thrust"] = figs.thrust_figure(runs, f_max, name=f"{tag}thrust.png")
    if "disturbance" in roles:
        out["disturbance"] = None
        if disturbance is not None and len(disturbance):
            out["disturbance"] = figs.disturbance_figure(disturbance, name=f"{tag}disturbance.png",
                                                         frame=disturbance_frame)
    return out


def import_sections(b: ReportBuilder, path: Path, t_start_s: float, tag: str = "",
                    runs: bool = True, audit_role: str = "answer") -> tuple[list[Section], Recording]:
    """The audit (the answer of an import report, ``audit_role``), the logged run (without ``runs``: left to a
    replay that shows it) and the controller."""
    rec, audit = read_import_dir(path)
    b.data["audit"] = audit
    sec = audit_section(b, audit, "Data audit")
    sections = [Section(sec.title, sec.paragraphs, sec.tables, sec.figures, sec.items, audit_role)]
    dist = rec.table("disturbance")[["X", "Y", "N"]] if rec.has("disturbance") else None
    if runs and rec.has("reference"):
        sections += run_sections(b, {"logged": rec}, prefix="runs", t_start_s=t_start_s, disturbance=dist,
                                 disturbance_frame="body frame (logged ground truth of a simulated run)", tag=tag)
    elif runs:
        sections.append(Section("Trajectory", paragraphs=(("No reference in this recording: no tracking metrics.",),),
                                figures=(figs.trajectory_figure({"logged": rec}, None, name=f"{tag}trajectory.png",
                                                                title="Trajectory"),), role="trajectories"))
        if rec.has("thrust"):  # a panel only where there is data
            f_max = float(dict(rec.meta.get("params") or {}).get("f_max", 6.0))
            sections.append(Section("Thrust", figures=(figs.thrust_figure({"logged": rec}, f_max,
                                                                          name=f"{tag}thrust.png"),), role="thrust"))
    if rec.has("controller"):
        from fieldkit.metrics import controller_summary

        s = controller_summary(rec)
        para: list[Cell] = ["Controller solve time: median ", b.num("controller.solve_ms_median",
                                                                    s["solve_ms"]["median"], 3),
                            " ms, p95 ", b.num("controller.solve_ms_p95", s["solve_ms"]["p95"], 3), " ms; ",
                            b.num("controller.failed_solves", s["failed_solves"]), " failed solve(s)"]
        if "relaxed_steps" in s:
            para += ["; ", b.num("controller.relaxed_steps", s["relaxed_steps"]), " relaxed (non-CBF) step(s)"]
        sections.append(Section("Controller", paragraphs=(tuple(para + ["."]),), role="controller"))
    return sections, rec


def _paper_params() -> dict[str, float]:
    from fieldkit.model.params import VesselParams

    return VesselParams().as_dict()


def identify_figures(table: Mapping[str, Any], recording: Recording | None = None) -> tuple[tuple, tuple]:
    """The identification's figures: its parameters against the paper's (when every one has a paper value),
    and, with the recording it was fitted on, the validation simulation and its residuals."""
    vessel, sysid = dict(table.get("vessel") or {}), dict(table.get("sysid") or {})
    ci = dict(sysid.get("ci95") or {})
    paper = _paper_params()
    names = [n for n in ci if n in vessel]
    params: tuple = ()
    if names and all(n in paper for n in names):
        params = (figs.params_figure(names, [vessel[n] for n in names], [tuple(ci[n]) for n in names],
                                     [paper[n] for n in names]),)
    validation = _validation_figures(vessel, sysid.get("thrust_gains"), recording) if recording is not None else ()
    return params, validation


def identify_sections(b: ReportBuilder, path: Path, table: Mapping[str, Any],
                      recording: Recording | None = None, figures: tuple[tuple, tuple] | None = None
                      ) -> list[Section]:
    """Parameters with 95 % intervals next to the paper's, validation numbers, warnings and, with the
    recording, a validation simulation and its residuals (``figures``: :func:`identify_figures` of the same
    table and recording, when they were drawn already, e.g. in another process)."""
    params_figs, vfigs = figures if figures is not None else identify_figures(table, recording)
    vessel, sysid = dict(table.get("vessel") or {}), dict(table.get("sysid") or {})
    std, ci = dict(sysid.get("std") or {}), dict(sysid.get("ci95") or {})
    paper = _paper_params()
    names = [n for n in ci if n in vessel]
    rows = []
    for n in names:
        lo, hi = ci[n]
        prior = paper.get(n)
        rows.append((n, b.num(f"params.{n}.value", vessel[n], 4), b.num(f"params.{n}.std", std.get(n), 4),
                     b.num(f"params.{n}.ci95_lo", lo, 4), b.num(f"params.{n}.ci95_hi", hi, 4),
                     b.num(f"params.{n}.paper", prior, 3),
                     b.num(f"params.{n}.vs_paper_pct", 100 * (vessel[n] - prior) / prior if prior else None, 1,
                           signed=True),
                     "yes" if prior is not None and lo <= prior <= hi else "no"))
    b.data["params_file"] = {"vessel": vessel, "sysid": sysid}
    sections = []
    paras = []
    gains = sysid.get("thrust_gains")
    if gains:
        paras.append(("Thrust gains f1..f4: ", *[x for i, g in enumerate(gains)
                                                 for x in ((", " if i else ""), b.num(f"thrust_gains.f{i + 1}", g, 3))],
                      "."))
    sections.append(Section("Identified parameters", paragraphs=tuple(paras), tables=(Table(
        "Parameters with 95 % intervals", ("parameter", "value", "std", "95 % low", "95 % high", "paper",
                                           "vs paper [%]", "paper inside 95 %"), tuple(rows),
        "Intervals: segment-clustered sandwich (see README, System identification)."),), figures=tuple(params_figs),
        role="identification"))
    val = dict(sysid.get("validation") or {})
    vparas: list[tuple[Cell, ...]] = []
    if val:
        vparas.append(("Held-back data, free simulation: position MAE ", b.num("validation.sim_mae_m",
                                                                              val.get("sim_mae_m"), 3),
                       " m with the identified model, ", b.num("validation.baseline_sim_mae_m",
                                                              val.get("baseline_sim_mae_m"), 3),
                       " m with the paper's; NRMSE u ", b.num("validation.nrmse_u", val.get("nrmse_u"), 3),
                       ", v ", b.num("validation.nrmse_v", val.get("nrmse_v"), 3), ", r ",
                       b.num("validation.nrmse_r", val.get("nrmse_r"), 3), " (0 is perfect, 1 as bad as the mean)."))
    if not vfigs:
        vparas.append(("Give the recording the parameters were identified from to see the validation "
                       "simulation and its residuals.",))
    items = tuple((str(w),) for w in sysid.get("warnings") or ())
    items += tuple((f"poorly identifiable: {n}",) for n in sysid.get("poorly_identifiable") or ())
    sections.append(Section("Validation and warnings", paragraphs=tuple(vparas), figures=vfigs, items=items,
                            role="validation"))
    return sections


def _validation_figures(vessel: Mapping[str, float], gains: Any, rec: Recording) -> tuple:
    """Validation windows of the hold-out simulated with the identified and the paper parameters."""
    from fieldkit.model.params import VesselParams
    from fieldkit.sysid.prepare import prepare
    from fieldkit.sysid.validation import simulate_windows

    try:
        prep = prepare(rec)
    except Exception:  # noqa: BLE001 - a recording sysid cannot use simply gets no validation figure
        return ()
    seg = prep.holdout
    if seg is None or seg.count == 0:
        return ()
    params = VesselParams(**{k: v for k, v in vessel.items()})
    X, start = simulate_windows(seg, params, tuple(gains or (1.0, 1.0, 1.0, 1.0)))
    Xp, _ = simulate_windows(seg, VesselParams())
    w = int(np.argmax(start >= 0))
    n = int(seg.n[w])
    t = seg.t[w, :n] - seg.t[w, 0]
    fig1 = figs.validation_figure(t, seg.y[w, :n], X[w, :n, 3:6], Xp[w, :n, 3:6])
    k = np.arange(seg.H.shape[1] + 1)
    ok = seg.mask & (k[None, :] > start[:, None]) & (start[:, None] >= 0)
    res = {f"{c} residual [{u}]": (seg.y[..., j] - X[..., 3 + j])[ok]
           for j, (c, u) in enumerate((("u", "m/s"), ("v", "m/s"), ("r", "rad/s")))}
    return fig1, figs.residual_figure(res)
