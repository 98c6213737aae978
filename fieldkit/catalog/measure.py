"""What one run contributes to the catalog: its content hash, and a row of plain values measured from it.

:func:`measure_run` is the work item the executor runs (in this process, a
process pool or on Dask): it imports the recording (or reuses an import
folder), writes the ``fieldkit import`` tables, counts the audit's findings,
computes the tracking metrics over the whole run and over the paper's field
window t ≥ 15 s (DESIGN §6), the water it met (reconstructed disturbance force
RMS and the current estimate), and identifies the hydrodynamic parameters
where the run's thrust excites every axis. Everything it returns is a plain
value, so the row is the same whichever executor made it; a run that fails
is a row with its ``error`` and nothing else measured.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from fieldkit.errors import FieldkitError, RecordingError

__all__ = ["RunTask", "measure_run", "warm_up", "content_hash", "is_import_dir", "FIELD_WINDOW_S", "PARAMS", "MEASURE_VERSION"]

#: Start of the paper's field window [s] (DESIGN §6: the field numbers are computed over t ≥ 15 s).
FIELD_WINDOW_S = 15.0
#: The identified parameters a row holds (value, 95 % interval).
PARAMS: tuple[str, ...] = ("m11", "m22", "m33", "d11", "d22", "d33")
#: Bumped when a row's definition changes (a re-add then measures the run again).
MEASURE_VERSION = 1
#: Least spread of the thrusters' force in every axis (share of its range) for a run to be identified. Tracking
#: runs of the paper's sine spread surge by 2-4 % and give intervals wider than the values after seconds of
#: fitting; the identification (excitation) runs spread every axis by 10-25 %.
IDENT_EXCITATION = 0.06
_CHUNK = 1 << 20


def warm_up(_: int = 0) -> int:
    """Import what measuring a run imports on its first run (a worker does it while the parent hashes the
    recordings: scipy.optimize and scipy.stats are about a CPU second); this process's id.

    The readers and decoders of the four formats, the metrics, the reconstruction, sysid and casadi, and the
    libraries they import lazily; an optional compression back end that is not installed is left to the run that
    needs it.
    """
    import sqlite3  # noqa: F401

    import casadi  # noqa: F401
    import pyarrow.pandas_compat  # type: ignore[import-untyped]  # noqa: F401
    import pyarrow.parquet  # type: ignore[import-untyped]  # noqa: F401
    import rosbags.serde  # noqa: F401
    import rosbags.typesys  # noqa: F401
    import scipy.interpolate  # noqa: F401
    import scipy.optimize  # noqa: F401
    import scipy.stats  # noqa: F401
    import yaml  # noqa: F401

    import fieldkit.compile.codecache  # noqa: F401
    import fieldkit.io.capability  # noqa: F401
    import fieldkit.io.decode.bulk  # noqa: F401
    import fieldkit.io.decode.emptyseq  # noqa: F401
    import fieldkit.io.decode.generic  # noqa: F401
    import fieldkit.io.decode.jsontopic  # noqa: F401
    import fieldkit.io.decode.topic  # noqa: F401
    import fieldkit.io.export  # noqa: F401
    import fieldkit.io.importer  # noqa: F401
    import fieldkit.io.readers.defcache  # noqa: F401
    import fieldkit.io.readers.mcapfile  # noqa: F401
    import fieldkit.io.readers.ros1file  # noqa: F401
    import fieldkit.io.readers.rosbag2_sqlite  # noqa: F401
    import fieldkit.io.readers.salvage  # noqa: F401
    import fieldkit.metrics  # noqa: F401
    import fieldkit.replay.current  # noqa: F401
    import fieldkit.replay.filters  # noqa: F401
    import fieldkit.replay.reconstruct  # noqa: F401
    import fieldkit.sysid.identify  # noqa: F401
    import fieldkit.sysid.prepare  # noqa: F401

    try:
        import zstandard  # noqa: F401
    except ImportError:
        pass
    return os.getpid()


def is_import_dir(path: Path) -> bool:
    """Whether ``path`` is a ``fieldkit import`` folder (``audit.json`` and ``state.parquet``)."""
    return path.is_dir() and (path / "audit.json").is_file() and (path / "state.parquet").is_file()


def _files(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise RecordingError(f"recording not found: {path}")
    return sorted(p for p in path.rglob("*") if p.is_file() and not p.name.startswith("."))


def content_hash(path: str | Path) -> str:
    """SHA-256 of the recording's bytes: of a file (what ``sha256sum`` prints), or of a folder's files in name order,
    each preceded by its relative name.

    The same bytes under another name or path give the same hash; any changed
    byte, added, removed or renamed storage file gives another.
    """
    path = Path(path)
    h = hashlib.sha256()
    for file in _files(path):
        if path.is_dir():
            h.update(str(file.relative_to(path)).encode("utf-8") + b"\0")
        with open(file, "rb") as fh:
            while chunk := fh.read(_CHUNK):
                h.update(chunk)
    return h.hexdigest()


@dataclass(frozen=True)
class RunTask:
    """One run to measure: where it is, its hash, where its tables go, and the controller if the user names it."""

    source: str
    content_hash: str
    runs_dir: str
    controller: str | None = None

    @property
    def run_id(self) -> str:
        return self.content_hash[:16]


def _start_utc(t0_ns: Any) -> datetime | None:
    try:
        t0 = int(t0_ns or 0)
    except (TypeError, ValueError):
        return None
    return datetime.fromtimestamp(t0 / 1e9, UTC) if t0 > 0 else None


def _vessel(mapping: Any) -> str | None:
    """The vessel's name: the namespace of its state topic (``/vessel/odom`` -> ``vessel``)."""
    if not isinstance(mapping, dict):
        return None
    for role in ("odom", "pose", "gps"):
        spec = mapping.get(role)
        if isinstance(spec, dict) and isinstance(spec.get("topic"), str):
            parts = [p for p in spec["topic"].split("/") if p]
            return parts[0] if len(parts) > 1 else None
    return None


def _controller(rec: Any, given: str | None) -> tuple[str | None, str]:
    if given:
        return given, "--controller"
    name = rec.meta.get("controller")
    if not name and rec.has("controller") and "controller" in rec.table("controller"):
        col = rec.table("controller")["controller"]
        name = next((str(v) for v in col if isinstance(v, str) and v), None)
    return (str(name), "controller info") if name else (None, "unknown")


def _load(task: RunTask) -> tuple[Any, dict[str, Any], Path]:
    """The recording, its audit dict (format, mapping, findings) and its import folder."""
    from fieldkit.io.export import export_tables
    from fieldkit.io.importer import open_recording
    from fieldkit.recording.findings import Finding
    from fieldkit.recording.recording import Recording

    src = Path(task.source)
    if is_import_dir(src):
        from fieldkit.report.recording_report import read_import_dir

        rec, audit = read_import_dir(src)
        findings = tuple(Finding(**f) for f in audit.get("findings") or ())
        meta = {**rec.meta, "t0_ns": audit.get("t0_ns") or 0}
        return Recording(rec.tables, meta, findings), audit, src
    rec = open_recording(src)
    folder = Path(task.runs_dir) / task.run_id
    if rec.has("state"):  # without a state the row says why (its no-state finding) and keeps the findings
        export_tables(rec, folder)
    audit = {k: rec.meta.get(k) for k in ("format", "mapping", "duration_s", "t0_ns")}
    return rec, audit, folder


def _metrics(rec: Any, row: dict[str, Any]) -> None:
    from fieldkit.metrics import position_mae, run_metrics

    if not rec.has("reference"):
        return
    for suffix, start in (("", 0.0), ("_field", FIELD_WINDOW_S)):
        if rec.has("thrust"):
            m = run_metrics(rec, start)
            row.update({f"mae{suffix}_m": m.mae_m, f"effort{suffix}_n": m.effort_n, f"rmse{suffix}_m": m.rmse_m,
                        f"samples{suffix}": m.samples, f"window{suffix or '_all'}": m.window})
        else:  # no thrust: the position error is still measured, the effort is not
            t, ex, ey = _position_errors(rec, start)
            rate = 1.0 / float(np.median(np.diff(t)))
            row.update({f"mae{suffix}_m": position_mae(ex, ey), f"rmse{suffix}_m": float(np.sqrt(np.mean(
                ex**2 + ey**2))), f"samples{suffix}": len(t),
                f"window{suffix or '_all'}": f"t ≥ {start:g} s, N = {len(t)} at {rate:.3g} Hz"})


def _position_errors(rec: Any, start: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State minus reference (interpolated to the state times) over t ≥ ``start``, for a run without thrust."""
    st, ref = rec.table("state"), rec.table("reference")
    st = st[st.index >= start]
    if len(st) < 2:
        raise RecordingError(f"fewer than two state samples in the window t ≥ {start:g} s")
    t = st.index.to_numpy(float)
    rt = ref.index.to_numpy(float)
    return (t, st["x"].to_numpy(float) - np.interp(t, rt, ref["x"].to_numpy(float)),
            st["y"].to_numpy(float) - np.interp(t, rt, ref["y"].to_numpy(float)))


def _water(rec: Any, row: dict[str, Any]) -> None:
    """Disturbance level: RMS of the reconstructed horizontal force (inertial X, Y) and the mean current speed."""
    from fieldkit.model.params import VesselParams
    from fieldkit.replay.current import split_current
    from fieldkit.replay.reconstruct import logged_table, reconstruct_disturbance

    table = logged_table(rec)
    tau = reconstruct_disturbance(rec, table=table)
    row["disturbance_rms_n"] = float(np.sqrt(np.mean(tau["X"].to_numpy(float) ** 2 + tau["Y"].to_numpy(float) ** 2)))
    row["disturbance_method"] = str(tau.attrs.get("method", ""))
    current = split_current(tau, table, VesselParams())
    row["current_speed_mps"] = float(current.attrs["current_mean_speed_mps"])


def _identify(rec: Any, row: dict[str, Any]) -> None:
    """The six hydrodynamic parameters with 95 % intervals, when the thrust excites surge, sway and yaw."""
    from fieldkit.errors import SysidError
    from fieldkit.model.params import VesselParams
    from fieldkit.sysid import identify
    from fieldkit.sysid.identify import excitation_warnings
    from fieldkit.sysid.prepare import prepare

    try:
        prep = prepare(rec)
        weak, _axes = excitation_warnings(prep.fit, VesselParams(), limit=IDENT_EXCITATION)
        if weak:  # a tracking run: the fit would take seconds and return intervals wider than the values
            row["ident_note"] = "not identified: " + "; ".join(w.split(":")[0] for w in weak)
            return
        fit = identify(rec)
    except SysidError as err:
        row["ident_note"] = f"not identified: {err}"
        return
    row["identified"] = True
    row["ident_note"] = f"{len(fit.warnings)} warning(s)" if fit.warnings else "ok"
    for est in fit.estimates:
        if est.name in PARAMS:
            row[est.name] = est.value
            row[f"{est.name}_lo"], row[f"{est.name}_hi"] = est.ci95
            row[f"{est.name}_std"] = est.std


def _findings(findings: Any) -> list[dict[str, Any]]:
    return [{"severity": f.severity, "kind": f.kind, "topic": f.topic, "detail": f.detail} for f in findings]


def measure_run(task: RunTask) -> dict[str, Any]:
    """The catalog row of ``task`` (column -> plain value) plus ``"findings"``: a list of finding dicts.

    Never raises for a bad recording: the error goes into the row's ``error``
    column and the other measurements stay NULL.
    """
    row: dict[str, Any] = {"run_id": task.run_id, "content_hash": task.content_hash, "source_path": task.source,
                           "measure_version": MEASURE_VERSION, "identified": False, "findings": []}
    try:
        rec, audit, folder = _load(task)
    except (FieldkitError, OSError, ValueError, KeyError, TypeError) as err:
        row["error"] = _one_line(err)
        return row
    row["findings"] = _findings(rec.findings)
    for sev in ("error", "warning", "info"):
        row[f"findings_{sev}"] = sum(1 for f in rec.findings if f.severity == sev)
    if not rec.has("state"):
        row["error"] = next((f.detail for f in rec.findings if f.kind == "no-state"), "no state table")
        row["format"] = audit.get("format")
        return row
    row.update(format=audit.get("format"), start_utc=_start_utc(rec.meta.get("t0_ns")), duration_s=rec.duration_s,
               vessel=_vessel(audit.get("mapping")), has_thrust=rec.has("thrust"),
               import_dir=_relative(folder, task.runs_dir))
    row["controller"], row["controller_source"] = _controller(rec, task.controller)
    for role in ("aligned", "state", "thrust", "reference"):
        file = folder / f"{role}.parquet"
        row[f"{role}_path"] = _relative(file, task.runs_dir) if file.is_file() else None
    steps = [("metrics", _metrics)]
    if rec.has("thrust"):
        steps += [("disturbance", _water), ("identification", _identify)]
    notes = []
    for what, step in steps:
        try:
            step(rec, row)
        except (FieldkitError, ValueError, np.linalg.LinAlgError) as err:
            notes.append(f"{what}: {_one_line(err)}")
    if notes:
        row["notes"] = "; ".join(notes)
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}


def _relative(path: Path, runs_dir: str) -> str:
    """``path`` relative to the catalog's folder when inside it (the catalog can move), else absolute."""
    base = Path(runs_dir).resolve().parent
    full = Path(path).resolve()
    return os.path.relpath(full, base) if full.is_relative_to(base) else str(full)


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__
