"""The one data type that flows through fieldkit: :class:`Recording`.

A recording is a set of time-indexed tables, one per *role*, in the internal
frame (DESIGN §2), plus metadata and audit findings. Importers, the simulator
and the replay create recordings; writers, metrics, sysid, report and viz only
read them.

Roles and their columns (all optional except ``state``):

========== =========================================================
state      ``x, y, psi, u, v, r``
thrust     ``f1, f2, f3, f4`` (commanded, N)
reference  ``x, y, psi, u, v, r``
disturbance``X, Y, N`` (τ_env in the body frame) and ``uc, vc`` (current
           velocity, inertial frame, m/s) — ground truth of simulated runs
imu        ``wz`` (yaw rate, internal frame), ``ax, ay`` (body accel.)
controller ``solve_ms, status`` (one row per control step)
========== =========================================================

Every table is indexed by ``t_s`` (float seconds since ``meta["t0_ns"]``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

import numpy as np
import pandas as pd

from fieldkit.errors import RecordingError
from fieldkit.recording.columns import STATE_COLUMNS, THRUST_COLUMNS
from fieldkit.recording.findings import SEVERITIES, Finding

__all__ = ["Recording", "Finding", "STATE_COLUMNS", "THRUST_COLUMNS", "SEVERITIES"]


def _frozen_table(df: pd.DataFrame, role: str) -> pd.DataFrame:
    if not isinstance(df, pd.DataFrame):
        raise RecordingError(f"table {role!r} must be a pandas DataFrame, got {type(df).__name__}")
    out = df.copy()
    out.index = pd.Index(np.asarray(out.index, dtype=float), name="t_s")
    if len(out.index) > 1 and not out.index.is_monotonic_increasing:
        out = out.sort_index(kind="stable")
    return out


@dataclass(frozen=True)
class Recording:
    """Time-indexed tables of one run (logged, simulated or replayed).

    Tables are copied on construction and handed out as cheap copy-on-write
    views, so a caller cannot change a recording in place: derive a new one
    with :meth:`with_tables` or :meth:`with_meta`.
    """

    tables: Mapping[str, pd.DataFrame]
    meta: Mapping[str, Any] = field(default_factory=dict)
    findings: tuple[Finding, ...] = ()

    def __post_init__(self) -> None:
        tables = {role: _frozen_table(df, role) for role, df in self.tables.items()}
        object.__setattr__(self, "tables", MappingProxyType(tables))
        object.__setattr__(self, "meta", MappingProxyType(dict(self.meta)))
        object.__setattr__(self, "findings", tuple(self.findings))

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        """Pickled as its plain parts (the read-only mappings are not picklable): for process pools and Dask."""
        return (type(self), (dict(self.tables), dict(self.meta), self.findings))

    # -- access ---------------------------------------------------------------
    def has(self, role: str) -> bool:
        return role in self.tables and not self.tables[role].empty

    def table(self, role: str) -> pd.DataFrame:
        """The table of ``role`` (a copy-on-write copy); a clear error if missing."""
        if role not in self.tables:
            have = ", ".join(sorted(self.tables)) or "none"
            raise RecordingError(f"recording has no {role!r} table (it has: {have})")
        return self.tables[role].copy(deep=False)

    @property
    def state(self) -> pd.DataFrame:
        return self.table("state")

    @property
    def thrust(self) -> pd.DataFrame:
        return self.table("thrust")

    @property
    def reference(self) -> pd.DataFrame:
        return self.table("reference")

    @property
    def t_s(self) -> np.ndarray:
        """Sample times of the state table."""
        return self.table("state").index.to_numpy()

    @property
    def duration_s(self) -> float:
        spans = [df.index[-1] - df.index[0] for df in self.tables.values() if len(df) > 1]
        return float(max(spans)) if spans else 0.0

    def states(self) -> np.ndarray:
        """State samples as an ``(n, 6)`` array."""
        return self.table("state")[list(STATE_COLUMNS)].to_numpy()

    # -- derivation -----------------------------------------------------------
    def with_tables(self, **tables: pd.DataFrame) -> Recording:
        return replace(self, tables={**self.tables, **tables})

    def with_meta(self, **meta: Any) -> Recording:
        return replace(self, meta={**self.meta, **meta})

    def window(self, t_start: float | None = None, t_end: float | None = None) -> Recording:
        """Recording restricted to ``t_start <= t_s <= t_end``."""
        lo = -np.inf if t_start is None else t_start
        hi = np.inf if t_end is None else t_end
        return replace(self, tables={r: df[(df.index >= lo) & (df.index <= hi)] for r, df in self.tables.items()})

    # -- tables ---------------------------------------------------------------
    def aligned(self, rate_hz: float | None = None, max_gap_s: float | None = None) -> pd.DataFrame:
        """State, thrust and reference on one uniform timebase, holes flagged (see :mod:`fieldkit.recording.align`)."""
        from fieldkit.recording.align import aligned

        return aligned(self.tables, rate_hz, max_gap_s)

    def to_pandas(self) -> pd.DataFrame:
        """All roles joined on the state timebase (columns prefixed by role except state/thrust).

        Other roles are matched to the nearest earlier sample (zero-order hold),
        which is exact for simulated runs where all roles share the controller clock.
        """
        base = self.table("state")
        parts = [base]
        for role, df in self.tables.items():
            if role == "state" or df.empty:
                continue
            prefix = "" if role == "thrust" else f"{role}_"
            numeric = df.select_dtypes(include=[np.number, "bool"])
            joined = pd.merge_asof(base[[]].reset_index(), numeric.add_prefix(prefix).reset_index(),
                                   on="t_s", direction="backward", tolerance=None).set_index("t_s")
            parts.append(joined)
        return pd.concat(parts, axis=1)

    def __repr__(self) -> str:
        roles = ", ".join(f"{r}[{len(df)}]" for r, df in self.tables.items())
        return f"Recording({roles}; {self.duration_s:.1f} s; {len(self.findings)} findings)"
