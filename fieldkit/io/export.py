"""Write an imported recording as analysis tables (the ``fieldkit import`` output), and read them back.

``DIR/aligned.parquet`` (:meth:`Recording.aligned`), one parquet per role
table (``state.parquet``, ``thrust.parquet``, ...; index ``t_s``), and
``DIR/audit.json`` (format, mapping used, per-topic audit numbers, findings).
:func:`read_aligned` turns an aligned table back into a :class:`Recording`,
and :func:`open_recording_or_aligned` accepts either a recording or an import.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fieldkit.atomic.fsops import run_jobs
from fieldkit.atomic.owner import check_folder, check_parent
from fieldkit.atomic.store import replace_dir
from fieldkit.atomic.temporaries import recover_hidden
from fieldkit.config import is_number
from fieldkit.errors import ConfigError, RecordingError
from fieldkit.jsonutil import dumps
from fieldkit.recording.columns import STATE_COLUMNS, THRUST_COLUMNS
from fieldkit.recording.findings import Finding

if TYPE_CHECKING:
    from fieldkit.io.imported import ImportedTables
    from fieldkit.io.mapping import TopicMapping
    from fieldkit.recording.recording import Recording

__all__ = ["ExportSummary", "export_tables", "write_import", "read_aligned", "read_import", "is_import_dir", "open_recording_or_aligned",
           "OUTPUT_FILES",
           "check_export_dir", "check_export_options", "MAX_RATE_HZ", "MAX_GAP_S"]

_ROLE_FILES = ("state", "thrust", "reference", "imu", "disturbance", "controller", "gps")
OUTPUT_FILES: tuple[str, ...] = ("aligned.parquet", "audit.json") + tuple(f"{r}.parquet" for r in _ROLE_FILES)


@dataclass(frozen=True)
class ExportSummary:
    """What :func:`export_tables` wrote."""

    out_dir: Path
    rows: int
    columns: tuple[str, ...]
    duration_s: float
    files: tuple[str, ...]
    findings: tuple[dict, ...]
    capabilities: tuple[dict, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"rows": self.rows, "columns": list(self.columns), "duration_s": self.duration_s,
                "findings": list(self.findings), "capabilities": list(self.capabilities)}


#: Highest rate of an aligned table [Hz]: beyond it the table only repeats samples (no ASV sensor is faster).
MAX_RATE_HZ = 10_000.0
#: Longest hole bridged in an aligned table [s].
MAX_GAP_S = 86_400.0


def check_export_options(rate_hz: float | None, max_gap_s: float | None) -> None:
    """Refuse an aligned-table rate or gap outside the sensible range, before any work.

    Raises:
        ConfigError: ``rate_hz`` not in (0, 10 kHz] or ``max_gap_s`` not in (0 s, one day].
    """
    if rate_hz is not None and not (is_number(rate_hz) and 0 < rate_hz <= MAX_RATE_HZ):
        raise ConfigError(f"the aligned-table rate must be in (0, {MAX_RATE_HZ:g}] Hz, got {rate_hz}")
    if max_gap_s is not None and not (is_number(max_gap_s) and 0 < max_gap_s <= MAX_GAP_S):
        raise ConfigError(f"the longest bridged gap must be in (0, {MAX_GAP_S:g}] s, got {max_gap_s}")


def check_export_dir(out_dir: str | Path) -> Path:
    """Check that ``out_dir`` can receive an import: absent, empty, or holding an earlier import only.

    Raises:
        ConfigError: ``out_dir`` is a file, holds other files, or its parent is missing.
    """
    out_dir = Path(out_dir)
    recover_hidden(out_dir)
    check_folder(out_dir, "import")  # new, empty, or an earlier import holding nothing else
    check_parent(out_dir)
    return out_dir


def export_tables(rec: Recording, out_dir: str | Path, rate_hz: float | None = None,
                  max_gap_s: float | None = None) -> ExportSummary:
    """Write the aligned table, the role tables and the audit of ``rec`` into ``out_dir``.

    The folder is built beside ``out_dir`` and swapped in only once complete
    (:func:`~fieldkit.atomic.store.replace_dir`): an existing one, which may only
    hold the outputs of an earlier import, stays intact until then, and an
    error or an interrupt leaves it as it was. Without a state table the role
    tables and the audit are still written into a new or empty folder (an
    earlier import is kept instead), then a :class:`RecordingError` says why
    no aligned table could be made.
    """
    return _export(rec, out_dir, rate_hz, max_gap_s, _frame_in_place)


def write_import(tables: ImportedTables, out_dir: str | Path, rate_hz: float | None = None,
                 max_gap_s: float | None = None) -> ExportSummary:
    """:func:`export_tables` of what :func:`~fieldkit.io.importer.read_tables` read: the same files, no pandas."""
    return _export(tables, out_dir, rate_hz, max_gap_s, _columns_in_place)


# The files of an import are written straight into the folder that replace_dir builds: nobody sees that folder
# before it is complete and flushed (replace_dir fsyncs every file and folder once, then swaps it in), so a
# temporary name, a rename and two fsyncs per file would only repeat that guarantee.

def _columns_in_place(table: Any, path: Path) -> Path:
    from fieldkit.recording.table import write_parquet

    write_parquet(table, path)
    return path


def _frame_in_place(df: Any, path: Path) -> Path:
    df.to_parquet(path, use_dictionary=[str(c) for c in df.columns if df[c].dtype.kind != "f"])  # as atomic_parquet
    return path


def _cells(table: Any) -> int:
    """Rows x columns of a table (a DataFrame or :class:`~fieldkit.recording.table.Columns`): its writing's cost."""
    return len(table) * (len(table.columns) + 1)


def side_by_side(jobs: Sequence[Callable[[], object]]) -> None:
    """Run ``jobs`` on this thread and one more, taken in their order (largest first); raise the first error.

    The parquet writer encodes and compresses with the GIL released, so two files are written at once
    on two cores. :func:`fieldkit.atomic.fsops.run_jobs`: no job starts after one failed or an interrupt,
    and the helper is joined before this returns or raises (nothing writes into the folder after that, so
    the caller's cleanup finds it complete); an interrupt is raised before any job's error.
    """
    run_jobs(jobs, 2, "fieldkit-write")


def _export(rec: Any, out_dir: str | Path, rate_hz: float | None, max_gap_s: float | None,
            write: Callable[[Any, Path], Path]) -> ExportSummary:
    from fieldkit.io.capability import recording_capabilities

    out_dir = check_export_dir(out_dir)
    check_export_options(rate_hz, max_gap_s)
    findings = tuple(f.to_dict() for f in rec.findings)
    capabilities = tuple(recording_capabilities(rec).to_dict())
    table = rec.aligned(rate_hz, max_gap_s) if rec.has("state") else None
    if table is None and (out_dir / "aligned.parquet").is_file():
        why = next((f.detail for f in rec.findings if f.kind == "no-state"), "no state table")
        raise RecordingError(f"{why}; the earlier import in {out_dir} is kept")
    audit = {k: rec.meta.get(k) for k in ("format", "paths", "t0_ns", "duration_s", "message_count", "mapping",
                                          "mapping_notes", "time_sources", "state_sources", "topics")}
    audit["findings"] = list(findings)
    audit["capabilities"] = list(capabilities)  # what the recording can answer (fieldkit.io.capability)
    tables = ([("aligned", table)] if table is not None else []) + [(r, rec.table(r)) for r in _ROLE_FILES if rec.has(r)]
    files = [f"{name}.parquet" for name, _t in tables] + ["audit.json"]
    with replace_dir(out_dir, "import") as tmp:
        jobs: list[Callable[[], object]] = [partial(write, t, tmp / f"{name}.parquet")
                                            for name, t in sorted(tables, key=lambda nt: -_cells(nt[1]))]
        jobs.append(partial((tmp / "audit.json").write_bytes, dumps(audit).encode("utf-8")))
        side_by_side(jobs)
    if table is None:
        why = next((f.detail for f in rec.findings if f.kind == "no-state"), "no state table")
        raise RecordingError(f"{why} (role tables and the audit are in {out_dir})")
    t = np.asarray(table.index if hasattr(table, "index") else table.t_s, float)
    duration = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    return ExportSummary(out_dir, len(table), tuple(table.columns), duration, tuple(files), findings, capabilities)


def read_aligned(path: str | Path) -> Recording:
    """An aligned table (``t_s`` index or column; ``x, y, psi, u, v, r, f1..f4``) as a :class:`Recording`.

    The position columns are optional (identification needs only velocities and thrusts).

    Raises:
        RecordingError: the file cannot be read or lacks a velocity or thrust column.
    """
    from fieldkit.inputs import read_parquet
    from fieldkit.recording.recording import Recording

    path = Path(path)
    df = read_parquet(path, "aligned table")  # its row count checked before it is read
    if "t_s" in df.columns:
        df = df.set_index("t_s")
    t = df.index.to_numpy(float) if df.index.dtype.kind in "fiu" else None
    if t is None or not np.all(np.isfinite(t)):
        raise RecordingError(f"{path} has no finite time column t_s (seconds) as index or column")
    if np.any(np.diff(t) <= 0):
        raise RecordingError(f"the time stamps t_s of {path} do not increase (a reversed, shuffled or duplicated "
                             "table); sort it by time, or import the recording again")
    missing = [c for c in (*STATE_COLUMNS[3:], *THRUST_COLUMNS) if c not in df.columns]
    if missing:
        again = ""
        if set(missing) == set(THRUST_COLUMNS) and (path.parent / "audit.json").is_file():
            again = ("; the import has no thrust: import again with `--thrust TOPIC`, or a `[thrust]` table in "
                     "`--mapping` (`fieldkit inspect` shows what the recording can answer)")
        raise RecordingError(f"{path} lacks column(s) {', '.join(missing)} needed for identification{again}")
    state_cols = [c for c in STATE_COLUMNS if c in df.columns]
    return Recording({"state": df[state_cols], "thrust": df[list(THRUST_COLUMNS)]},
                     {"source": str(path), "t0_ns": 0})


def is_import_dir(path: str | Path) -> bool:
    """Whether ``path`` is a folder ``fieldkit import`` wrote (its ``audit.json``, no ``result.json``)."""
    path = Path(path)
    return path.is_dir() and (path / "audit.json").is_file() and not (path / "result.json").exists()


def read_import(path: str | Path) -> tuple[Recording, dict[str, Any]]:
    """The recording (every role table) and the audit of a ``fieldkit import`` folder.

    The recording's ``meta`` carries what the import knew: ``t0_ns``, ``paths``, the mapping, the topics
    and the controller that flew (from the controller table), so a replay of the folder needs no bag.

    Raises:
        RecordingError: no ``state.parquet`` (the import found no vessel state), an unreadable table, or an
            ``audit.json`` that is not a JSON object.
    """
    from fieldkit.inputs import load_json, read_parquet
    from fieldkit.recording.recording import Recording

    path = Path(path)
    tables = {}
    for role in _ROLE_FILES:
        file = path / f"{role}.parquet"
        if file.exists():
            tables[role] = read_parquet(file, f"{role} table")  # row count checked before it is read
    try:
        audit = load_json(path / "audit.json", "audit file")  # bounded, strict (no duplicate keys, no NaN)
    except ConfigError as err:
        raise RecordingError(str(err)) from None
    if not isinstance(audit, dict):
        raise RecordingError(f"audit file {path / 'audit.json'} must hold a JSON object")
    if "state" not in tables:
        raise RecordingError(f"{path} holds no state.parquet: the import found no vessel state")
    paths = [str(p) for p in audit.get("paths") or []]
    meta: dict[str, Any] = {"t0_ns": int(audit.get("t0_ns") or 0), "source": ", ".join(paths) or str(path),
                            "paths": paths, "import_dir": str(path)}
    for key in ("format", "mapping", "topics", "duration_s", "message_count"):
        if audit.get(key) is not None:
            meta[key] = audit[key]
    controller = tables.get("controller")
    if controller is not None and "controller" in controller.columns and len(controller):
        meta["controller"] = str(controller["controller"].iloc[0])
    findings = []
    for f in audit.get("findings") or []:
        try:
            findings.append(Finding(str(f["severity"]), str(f["kind"]), f.get("topic"), str(f["detail"])))
        except (KeyError, TypeError, ValueError, AttributeError):
            continue  # a finding changed by hand is left out of the recording; the audit keeps it
    return Recording(tables, meta, tuple(findings)), audit


def open_recording_or_aligned(paths: Sequence[str | Path], mapping: TopicMapping | None = None) -> Recording:
    """A recording from bag(s) (:func:`~fieldkit.io.open_recording`), or from an import's ``aligned.parquet``.

    One path that is an ``aligned.parquet`` file, or a directory holding one (an import
    folder), is read with :func:`read_aligned`; anything else is opened as a recording.
    """
    from fieldkit.io.importer import open_recording

    plist = [Path(p) for p in paths]
    if len(plist) == 1:
        aligned = plist[0] / "aligned.parquet" if plist[0].is_dir() else plist[0]
        if aligned.suffix == ".parquet" and aligned.is_file():
            return read_aligned(aligned)
    missing = [str(p) for p in plist if not p.exists()]
    if missing:
        raise RecordingError(f"recording not found: {', '.join(missing)}")
    return open_recording([str(p) for p in plist], mapping=mapping)
