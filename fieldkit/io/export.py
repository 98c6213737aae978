"""Write an imported recording as analysis tables: the ``fieldkit import`` output.

``DIR/aligned.parquet`` (:meth:`Recording.aligned`), one parquet per role
table (``state.parquet``, ``thrust.parquet``, ...; index ``t_s``), and
``DIR/audit.json`` (format, mapping used, per-topic audit numbers, findings).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fieldkit.errors import ConfigError, RecordingError
from fieldkit.io.recording import Recording

__all__ = ["ExportSummary", "export_tables", "OUTPUT_FILES"]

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

    def to_dict(self) -> dict[str, Any]:
        return {"rows": self.rows, "columns": list(self.columns), "duration_s": self.duration_s,
                "findings": list(self.findings)}


def _prepare(out_dir: Path) -> None:
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"cannot write {out_dir}: it is a file, not a directory")
    if out_dir.is_dir():
        foreign = sorted(p.name for p in out_dir.iterdir() if p.name not in OUTPUT_FILES)
        if foreign:
            raise ConfigError(f"cannot write {out_dir}: it holds files fieldkit import did not write "
                              f"({', '.join(foreign[:3])}{' ...' if len(foreign) > 3 else ''}); choose an empty directory")
        for name in OUTPUT_FILES:  # a re-import replaces every output of the previous one
            (out_dir / name).unlink(missing_ok=True)
        return
    if not out_dir.parent.is_dir():
        raise ConfigError(f"cannot write {out_dir}: directory {out_dir.parent} does not exist")
    try:
        out_dir.mkdir()
    except OSError as err:
        raise ConfigError(f"cannot create {out_dir}: {err.strerror or err}") from None


def _json_safe(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    return obj


def _parquet(df: Any, path: Path) -> None:
    """Parquet without dictionary encoding of float columns (it never pays for measurements, and costs ~7x)."""
    df.to_parquet(path, use_dictionary=[str(c) for c in df.columns if df[c].dtype.kind != "f"])


def export_tables(rec: Recording, out_dir: str | Path, rate_hz: float | None = None,
                  max_gap_s: float | None = None) -> ExportSummary:
    """Write the aligned table, the role tables and the audit of ``rec`` into ``out_dir``.

    The directory is created if needed; an existing one may only hold the
    outputs of an earlier import (they are replaced). Without a state table
    the role tables and the audit are still written, then a
    :class:`RecordingError` says why no aligned table could be made.
    """
    out_dir = Path(out_dir)
    _prepare(out_dir)
    files = []
    for role in _ROLE_FILES:
        if rec.has(role):
            _parquet(rec.table(role), out_dir / f"{role}.parquet")
            files.append(f"{role}.parquet")
    findings = tuple(f.to_dict() for f in rec.findings)
    audit = {k: rec.meta.get(k) for k in ("format", "paths", "t0_ns", "duration_s", "message_count", "mapping",
                                          "mapping_notes", "time_sources", "state_sources", "topics")}
    audit["findings"] = list(findings)
    (out_dir / "audit.json").write_text(json.dumps(_json_safe(audit), indent=2) + "\n", encoding="utf-8")
    files.append("audit.json")
    if not rec.has("state"):
        why = next((f.detail for f in rec.findings if f.kind == "no-state"), "no state table")
        raise RecordingError(f"{why} (role tables and the audit are in {out_dir})")
    table = rec.aligned(rate_hz, max_gap_s)
    _parquet(table, out_dir / "aligned.parquet")
    files.insert(0, "aligned.parquet")
    duration = float(table.index[-1] - table.index[0]) if len(table) > 1 else 0.0
    return ExportSummary(out_dir, len(table), tuple(table.columns), duration, tuple(files), findings)
