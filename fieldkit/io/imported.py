"""What an import read, as NumPy columns: :class:`ImportedTables` (the tables of a recording before pandas).

:func:`fieldkit.io.importer.read_tables` returns it and ``fieldkit import``
writes it (:func:`fieldkit.io.export.write_import`) without building a
DataFrame; :meth:`ImportedTables.to_recording` is the
:class:`~fieldkit.recording.recording.Recording` that
:func:`~fieldkit.io.importer.open_recording` hands a user. The two table
steps of the importer that pandas did live here, on columns:
:func:`finite_table` (NaN for NaN/Inf and absurd values, with a finding) and
:func:`outer_join` (two tables of one role on the union of their times).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from fieldkit.recording.findings import Finding
from fieldkit.recording.table import Columns

if TYPE_CHECKING:
    from fieldkit.recording.recording import Recording

__all__ = ["ImportedTables", "finite_table", "outer_join", "MAX_MAGNITUDE"]

#: a converted sample beyond this magnitude (m, m/s, rad, N, ...) is no measurement (1e308 overflows anyway)
MAX_MAGNITUDE = 1e12


@dataclass(frozen=True)
class ImportedTables:
    """The role tables (time-ordered :class:`Columns`), metadata and findings of one import."""

    tables: Mapping[str, Columns]
    meta: Mapping[str, Any] = field(default_factory=dict)
    findings: tuple[Finding, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "tables", MappingProxyType({r: t.normalized() for r, t in self.tables.items()}))
        object.__setattr__(self, "meta", MappingProxyType(dict(self.meta)))
        object.__setattr__(self, "findings", tuple(self.findings))

    def has(self, role: str) -> bool:
        return role in self.tables and not self.tables[role].empty

    def table(self, role: str) -> Columns:
        return self.tables[role]

    def aligned(self, rate_hz: float | None = None, max_gap_s: float | None = None) -> Columns:
        """State, thrust and reference on one timebase (:func:`fieldkit.recording.align.align_columns`)."""
        from fieldkit.recording.align import align_columns

        return align_columns(self.tables, rate_hz, max_gap_s)

    def to_recording(self) -> Recording:
        """The :class:`Recording` of these tables (pandas DataFrames, as the library hands out)."""
        from fieldkit.recording.recording import Recording

        return Recording({r: t.to_frame() for r, t in self.tables.items()}, self.meta, self.findings)


def _numeric(values: Any) -> np.ndarray | None:
    """``values`` as an array when pandas counts the column as a number (ints, floats, complex; not bool)."""
    arr = values if isinstance(values, np.ndarray) else np.asarray(values) if len(values) else None
    return arr if arr is not None and arr.ndim == 1 and arr.dtype.kind in "iufc" else None


def finite_table(role: str, table: Columns, findings: list[Finding]) -> Columns:
    """``table`` with NaN for every value that is NaN/Inf or beyond :data:`MAX_MAGNITUDE` after conversion.

    Such values are never passed on as samples (the alignment treats NaN as missing), and the
    role gets a ``nonfinite`` finding naming the columns, so a 1e308 that a frame conversion
    turned into Inf, or a NaN thrust, cannot reach identification or a solver as data. Once one
    value is bad, every numeric column of the table becomes float64 (as pandas assigned them).
    """
    num = {c: a for c, v in table.data.items() if (a := _numeric(v)) is not None}
    if not num or not len(table):
        return table
    bad = {c: ~(np.abs(a.astype(float)) <= MAX_MAGNITUDE) for c, a in num.items()}
    cols = [c for c, b in bad.items() if b.any()]
    if not cols:
        return table
    rows = int(np.logical_or.reduce([bad[c] for c in cols]).sum())
    findings.append(Finding("warning", "nonfinite", None,
                            f"{role}: {rows} of {len(table)} samples hold NaN/Inf or values beyond {MAX_MAGNITUDE:g} "
                            f"({', '.join(map(str, cols))}); those values are treated as missing"))
    data = dict(table.data)
    for c, a in num.items():
        data[c] = np.where(bad[c], np.nan, a.astype(float))
    return Columns(table.t_s, data)


def outer_join(left: Columns, right: Columns) -> Columns:
    """Both tables' columns on the union of their times, as ``DataFrame.join(how="outer")``.

    Tables on the same times (a simulated run logs disturbance and current together) are merged
    directly; any other pair goes through pandas, which owns the semantics of that join.
    """
    t_left, t_right = np.asarray(left.t_s, float), np.asarray(right.t_s, float)
    overlap = set(left.data) & set(right.data)
    if not overlap and len(t_left) == len(t_right) and np.array_equal(t_left, t_right) and (
            len(t_left) < 2 or bool(np.all(np.diff(t_left) > 0))):
        return Columns(left.t_s, {**left.data, **right.data})
    return Columns.from_frame(left.to_frame().join(right.to_frame(), how="outer"))
