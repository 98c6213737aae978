"""What a recording can answer, before any analysis runs: one row per analysis, *yes* or *no: why, and the fix*.

``inspect``, ``import`` and ``map`` end with this table, so a bag without
thrust says *identification: no* before ``identify`` fails on it. The rows:

==================  =====================================================
audit               always (topics, rates, gaps, findings)
trajectory metrics  a vessel position and a reference to track
identification      velocities u, v, r and thrust that vary, for at least
                    two fit segments ahead of the validation hold-out
open-loop replay    state, thrust (to reconstruct the water) and reference
closed-loop replay  the same, and the controller that flew
report              a vessel state to draw
==================  =====================================================

Each missing piece names the real option that supplies it (``--thrust TOPIC``
of ``import``/``identify``, a ``[thrust]`` table in ``--mapping``,
``--logged-controller`` of ``replay``) and, where ``map`` found a likely
topic, that topic. The table is data (:meth:`CapabilityTable.to_dict`, in the
``--json`` output and in an import's ``audit.json``); the CLI renders it.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from fieldkit.recording.table import Columns

if TYPE_CHECKING:
    from fieldkit.io.imported import ImportedTables
    from fieldkit.recording.recording import Recording

__all__ = ["Capability", "CapabilityTable", "recording_capabilities", "CAPABILITIES", "MIN_IDENTIFY_S"]

#: The analyses, in the order the table lists them.
CAPABILITIES: tuple[str, ...] = ("audit", "trajectory metrics", "identification", "open-loop replay",
                                 "closed-loop replay", "report")
#: Shortest run ``identify`` fits with its defaults: two 20 s segments (``--segment-s``) ahead of the 20 %
#: hold-out (``--holdout``) kept for validation [s].
MIN_IDENTIFY_S = 2 * 20.0 / (1.0 - 0.2)
#: Fraction of state rows whose velocities must be finite for identification.
_MIN_FINITE = 0.5


@dataclass(frozen=True)
class Capability:
    """One analysis: whether the recording can answer it, what it uses (``ok``) or why not, and the fix."""

    name: str
    ok: bool
    detail: str
    fix: str = ""

    @property
    def answer(self) -> str:
        """``"yes"`` or ``"no: why; fix"`` on one line."""
        return "yes" if self.ok else f"no: {self.detail}" + (f"; {self.fix}" if self.fix else "")

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "ok": self.ok, "detail": self.detail, "fix": self.fix}


@dataclass(frozen=True)
class CapabilityTable:
    """The rows of :data:`CAPABILITIES` for one recording."""

    rows: tuple[Capability, ...]

    def __getitem__(self, name: str) -> Capability:
        for row in self.rows:
            if row.name == name:
                return row
        raise KeyError(name)

    def __iter__(self) -> Iterator[Capability]:
        return iter(self.rows)

    def to_dict(self) -> list[dict[str, Any]]:
        return [r.to_dict() for r in self.rows]

    def lines(self) -> list[str]:
        """Plain ``name: yes`` / ``name: no: why; fix`` lines."""
        return [f"{r.name}: {r.answer}" for r in self.rows]


def _candidates(rec: Recording | ImportedTables) -> Mapping[str, tuple[Any, ...]]:
    """Every candidate topic per role group, from what the importer saw (none for a table read from an import)."""
    from types import SimpleNamespace

    from fieldkit.io.guess import Assessment, rank_candidates

    topics = rec.meta.get("topics") or ()
    if not topics:
        return {}
    try:
        channels = [SimpleNamespace(topic=t["topic"], msgtype=t["msgtype"], count=t["count"]) for t in topics]
        assessed = {t: Assessment(**a) for t, a in (rec.meta.get("assessed") or {}).items()}
        return rank_candidates(channels, assessed)
    except (KeyError, TypeError):
        return {}


#: role key -> (what it is, the flags that map it, the mapping tables that map it, the candidate group)
_ROLES: dict[str, tuple[str, tuple[str, ...], tuple[str, ...], str]] = {
    "state": ("vessel state", ("odom", "pose"), ("odom", "pose", "gps"), "state"),
    "thrust": ("thrust", ("thrust",), ("thrust",), "thrust"),
    "reference": ("reference", ("reference",), ("reference",), "reference"),
}


def _or(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " or " + items[-1]


class _Fixes:
    """The fix texts, worded for a bag (map a topic) or for an import folder (import again)."""

    def __init__(self, rec: Recording | ImportedTables, imported: bool) -> None:
        self.candidates = _candidates(rec)
        self.used = {str(s.get("topic")) for s in (rec.meta.get("mapping") or {}).values() if isinstance(s, Mapping)}
        self.imported = imported

    def missing(self, *roles: str) -> tuple[str, str]:
        """Why and the fix for missing ``roles``: ``("no thrust topic", "map one with `--thrust TOPIC` or a
        `[thrust]` table in `--mapping`")``; a likely topic the guess left unused is named and put in the flag."""
        whats, flags, tables, hints = [], [], [], []
        for role in roles:
            what, role_flags, role_tables, group = _ROLES[role]
            best = next((c for c in self.candidates.get(group, ()) if c.topic not in self.used), None)
            topic = best.topic if best is not None else "TOPIC"
            whats.append(what)
            flags.append([f"`--{f} {topic}`" for f in role_flags])
            tables.append([f"`[{t}]`" for t in role_tables])
            if best is not None:
                hints.append(f"{best.topic} ({best.msgtype}) may be the {what}")
        why = f"no {_or(whats)} topic" + (f" ({'; '.join(hints)})" if hints else "")
        if self.imported:
            how = "import again with"
        else:
            how = "map one with" if len(roles) == 1 else "map them with"
        if len(roles) == 1:
            article = "an" if tables[0][0][2] in "aeiou" else "a"
            return why, f"{how} {_or(flags[0])}, or {article} {_or(tables[0])} table in `--mapping`"
        return why, (f"{how} {' and '.join('/'.join(f) for f in flags)}, or {' and '.join('/'.join(t) for t in tables)}"
                     " tables in `--mapping`")


def _columns(table: Any) -> Columns:
    return table if isinstance(table, Columns) else Columns.from_frame(table)


def recording_capabilities(rec: Recording | ImportedTables, *, imported: bool = False) -> CapabilityTable:
    """What ``rec`` can answer (see the module docstring).

    Args:
        rec: A recording as :func:`~fieldkit.io.open_recording` returns it (its ``meta`` names the mapping
            and the topics), or as read back from an import folder; or the
            :class:`~fieldkit.io.imported.ImportedTables` of ``fieldkit import``.
        imported: ``rec`` was read from an import folder: a missing role is fixed by importing again.
    """
    fixes = _Fixes(rec, imported)
    findings = [f for f in rec.findings if f.severity != "info"]
    topics = len(rec.meta.get("topics") or ())
    audit = Capability("audit", True, (f"{topics} topics, " if topics else "")
                       + f"{len(findings)} warning/error finding(s)")
    has_state = rec.has("state")
    state = _columns(rec.table("state")) if has_state else None
    position = state is not None and {"x", "y"} <= set(state.columns) and int(
        np.sum(np.all(np.isfinite(state.floats("x", "y")), axis=1))) >= 2
    have = {"state": position, "thrust": rec.has("thrust"), "reference": rec.has("reference")}

    if not position:
        metrics = Capability("trajectory metrics", False, *fixes.missing("state"))
    elif not have["reference"]:
        metrics = Capability("trajectory metrics", False, *fixes.missing("reference"))
    else:
        metrics = Capability("trajectory metrics", True, "MAE, cross-track error and effort against the reference")
    ident = _identification(rec, state, fixes)
    lacking = [r for r in ("state", "thrust", "reference") if not have[r]]
    if lacking:
        open_loop = Capability("open-loop replay", False, *fixes.missing(*lacking))
        closed = Capability("closed-loop replay", False, *fixes.missing(*lacking))
    else:
        open_loop = Capability("open-loop replay", True, "the controllers' commands at the logged states")
        closed = _closed_loop(rec)
    report = (Capability("report", True, "`fieldkit report` of its import (audit, "
                         + ("tracking metrics" if metrics.ok else "trajectory") + ")") if has_state else
              Capability("report", False, *fixes.missing("state")))
    return CapabilityTable((audit, metrics, ident, open_loop, closed, report))


def _identification(rec: Recording | ImportedTables, state: Columns | None, fixes: _Fixes) -> Capability:
    name = "identification"
    if state is None:
        return Capability(name, False, *fixes.missing("state"))
    if not rec.has("thrust"):
        return Capability(name, False, *fixes.missing("thrust"))
    cols = [c for c in ("u", "v", "r") if c in state.columns]
    nu = state.floats(*cols)
    good = np.all(np.isfinite(nu), axis=1) if len(cols) == 3 else np.zeros(len(state), bool)
    if not len(good) or float(good.mean()) < _MIN_FINITE:
        return Capability(name, False, "no usable velocities u, v, r", "map a topic with a twist (`--odom TOPIC`, "
                          "`--twist TOPIC`) or a `[twist]` table in `--mapping`")
    if float(np.ptp(nu[good], axis=0).max()) <= 1e-9:
        return Capability(name, False, "the velocities never change", "identify from a run with motion, such as "
                          "an excitation run")
    thrust = _columns(rec.table("thrust"))
    f = thrust.floats(*thrust.columns)
    f = f[np.isfinite(f)]
    if f.size and float(np.ptp(f)) <= 1e-9 * max(1.0, float(np.abs(f).max())):
        return Capability(name, False, f"the thrust never changes (all {f[0]:g} N)", "identify from a run with "
                          "varying thrust, such as an excitation run")
    t = np.asarray(state.t_s, float)
    span = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    if span < MIN_IDENTIFY_S:
        return Capability(name, False, f"the run is {span:.1f} s long; the default fit needs {MIN_IDENTIFY_S:g} s "
                          "(two 20 s segments ahead of the 20 % hold-out)",
                          "record a longer run, or lower `--segment-s` / `--holdout` of identify")
    return Capability(name, True, f"velocities and thrust over {span:.0f} s")


def _closed_loop(rec: Recording | ImportedTables) -> Capability:
    from fieldkit.control.names import CONTROLLER_NAMES

    name = "closed-loop replay"
    flew = rec.meta.get("controller")
    choices = ", ".join(CONTROLLER_NAMES)
    if not flew:
        return Capability(name, False, "the recording does not name the controller that flew (no controller info)",
                          f"pass `--logged-controller NAME` to replay ({choices})")
    if str(flew) not in CONTROLLER_NAMES:
        return Capability(name, False, f"the logged controller {str(flew)!r} is not one fieldkit replays",
                          f"pass `--logged-controller` with the closest of {choices}")
    return Capability(name, True, f"counterfactual replays against the closure replay of {flew}")
