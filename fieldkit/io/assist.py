"""Mapping assistant: a commented mapping TOML proposed from what a recording holds (``fieldkit map``).

:func:`propose_mapping` imports the recording with guessed roles (so the
plausibility checks run on the data), ranks every candidate topic per role
(:func:`fieldkit.io.guess.rank_candidates`) and keeps the warnings.
:func:`render_mapping` writes it as TOML: for each role every candidate with
its score and why, the chosen one active (exactly what the guess used, so
``import --mapping`` of the file unchanged gives the same tables), the others
commented out, PWM-like topics with a template curve to fill in, and the
plausibility warnings next to the role they concern.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fieldkit.io.capability import CapabilityTable, recording_capabilities
from fieldkit.io.guess import PWM_TYPES, Assessment, Candidate, rank_candidates
from fieldkit.recording.findings import Finding

__all__ = ["MappingProposal", "propose_mapping", "render_mapping", "write_mapping"]

#: Roles in file order, with the candidate group each one draws from.
_SECTIONS: tuple[tuple[str, str, str], ...] = (
    ("state", "odom|pose|gps", "vessel state: position, heading (and velocity)"),
    ("twist", "twist", "velocity, when the state source has none or an unusable one"),
    ("heading", "heading", "heading of a GPS-only boat (compass degrees clockwise from north by default)"),
    ("thrust", "thrust", "f1..f4 [N]: arrays in N, or PWM/actuator values with a curve"),
    ("reference", "reference", "the reference the controller tracked"),
    ("imu", "imu", "IMU (yaw rate, accelerations, orientation)"),
    ("disturbance", "disturbance", "ground-truth disturbance (simulated runs)"),
    ("current", "current", "ground-truth current (simulated runs)"),
    ("controller", "controller", "controller diagnostics (solve time, status)"),
)
_PLAUSIBILITY = ("geodetic-position", "twist-implausible", "heading-offset", "implausible-motion", "state-from-gps",
                 "role-skipped", "no-state", "derived-velocity")
_PWM_TEMPLATE = "[[1100, -6.0], [1500, 0.0], [1900, 6.0]]"


@dataclass(frozen=True)
class MappingProposal:
    """What ``fieldkit map`` found: the roles the guess used, every candidate, the warnings."""

    paths: tuple[str, ...]
    roles: Mapping[str, Mapping[str, Any]]
    candidates: Mapping[str, tuple[Candidate, ...]]
    findings: tuple[Finding, ...] = ()
    notes: tuple[str, ...] = ()
    state_sources: Mapping[str, str] = field(default_factory=dict)
    capabilities: CapabilityTable = field(default_factory=lambda: CapabilityTable(()))

    def to_dict(self) -> dict[str, Any]:
        return {"paths": list(self.paths), "roles": {r: dict(v) for r, v in self.roles.items()},
                "candidates": {r: [c.to_dict() for c in cs] for r, cs in self.candidates.items()},
                "findings": [f.to_dict() for f in self.findings], "notes": list(self.notes),
                "state_sources": dict(self.state_sources), "capabilities": self.capabilities.to_dict()}


def propose_mapping(paths: str | Path | Sequence[str | Path]) -> MappingProposal:
    """Import ``paths`` with guessed roles and collect the ranking and the plausibility warnings.

    Raises:
        RecordingError: Not a recording.
    """
    from types import SimpleNamespace

    from fieldkit.io.importer import open_recording

    rec = open_recording(paths)
    channels = [SimpleNamespace(topic=t["topic"], msgtype=t["msgtype"], count=t["count"])
                for t in rec.meta.get("topics", ())]
    assessed = {t: Assessment(**a) for t, a in rec.meta.get("assessed", {}).items()}
    used = {r: s for r, s in rec.meta["mapping"].items() if r in rec.meta.get("time_sources", {})}
    findings = tuple(f for f in rec.findings if f.kind in _PLAUSIBILITY or f.severity == "error")
    return MappingProposal(tuple(rec.meta["paths"]), used, rank_candidates(channels, assessed), findings,
                           tuple(rec.meta.get("mapping_notes", ())), dict(rec.meta.get("state_sources", {})),
                           recording_capabilities(rec))


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(float(value)) if isinstance(value, float) else str(value)
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return json.dumps(str(value))  # a TOML basic string is a JSON string


def _role_lines(role: str, spec: Mapping[str, Any], frame: str, time: str) -> list[str]:
    lines = [f"[{role}]", f"topic = {_toml(spec['topic'])}"]
    if spec.get("frame", frame) != frame or role == "heading":
        lines.append(f"frame = {_toml(spec['frame'])}")
    if spec.get("time", time) != time:
        lines.append(f"time = {_toml(spec['time'])}")
    for key in ("position", "velocity", "velocity_frame", "unit", "yaw_offset_deg", "fields", "channels", "scale",
                "offset"):
        if key in spec and not (key == "scale" and list(spec[key]) == [1.0] * 4) and \
                not (key == "offset" and list(spec[key]) == [0.0] * 4) and \
                not (key == "channels" and list(spec[key]) == [0, 1, 2, 3]):
            lines.append(f"{key} = {_toml(spec[key])}")
    return lines


def _why(c: Candidate) -> str:
    return "; ".join(c.why)


def render_mapping(proposal: MappingProposal, frame: str = "enu", time: str = "header") -> str:
    """The proposal as a commented mapping TOML (see the module docstring)."""
    from fieldkit import __version__
    from fieldkit.safe_text import escape

    out = [f"# fieldkit topic mapping proposed for {', '.join(proposal.paths)} (fieldkit {__version__} map).",
           "# Each role lists every candidate topic, best first, with its score and why; the active table is",
           "# what the guess used, the others are commented out. Edit, then import with this file as --mapping.",
           "", f"frame = {_toml(frame)}   # \"enu\" (REP-103 map ENU / base_link FLU) or \"ned\" (the internal frame)",
           f"time = {_toml(time)}    # \"header\" stamps (log time where there is none) or \"log\"", ""]
    for src, line in (("state", s) for s in _state_lines(proposal.state_sources)):
        out.append(f"# {src} {line}")
    by_topic: dict[str | None, list[Finding]] = {}
    for f in proposal.findings:
        by_topic.setdefault(f.topic, []).append(f)
    for group, roles, what in _SECTIONS:
        cands = proposal.candidates.get(group, ())
        active = [r for r in roles.split("|") if r in proposal.roles]
        if not cands and not active:
            if group in _STUBS:
                out += ["", f"# -- {group}: {what}"] + _stub(group)
            continue
        out += ["", f"# -- {group}: {what}"]
        for c in cands:
            mark = "*" if any(proposal.roles[r]["topic"] == c.topic for r in active) else " "
            out.append(f"#  {mark} {c.topic} ({c.msgtype}) score {c.score}: {_why(c)}")
        for r in active:
            spec = proposal.roles[r]
            for f in by_topic.get(spec["topic"], ()):
                out.append(f"# {f.severity}: {f.kind}: {f.detail}")
            out += _role_lines(r, spec, frame, time)
        if not active and cands:
            out += _template(group, cands[0])
    if proposal.notes or by_topic.get(None):
        out += ["", "# -- notes"] + [f"# {n}" for n in proposal.notes]
        out += [f"# {f.severity}: {f.kind}: {f.detail}" for f in by_topic.get(None, ())]
    if proposal.capabilities.rows:
        out += ["", "# -- what this recording can answer with this mapping"]
        out += [f"# {line}" for line in proposal.capabilities.lines()]
    # a comment holding a name from the recording stays one comment line (a newline there would inject TOML)
    return "\n".join(escape(line) if line.startswith("#") and escape(line) != line.replace("\\", "\\\\")
                     else line for line in out) + "\n"


def _state_lines(sources: Mapping[str, str]) -> list[str]:
    from fieldkit.io.state import state_source_lines

    return [line.split(" ", 1)[1] for line in state_source_lines(sources)]


#: Commented stubs for the roles the analyses need, written where the recording has no candidate topic at all.
_STUBS: dict[str, tuple[str, ...]] = {
    "state": ("[odom]", 'topic = "/your/odometry"   # nav_msgs/Odometry; or a [pose] table (PoseStamped) with a '
              "[twist] table, or a [gps] table (NavSatFix) with a [heading] table"),
    "thrust": ("[thrust]", 'topic = "/your/thrusters"   # Float32/Float64MultiArray of f1..f4 [N], or PWM values '
               "with a pwm curve", "channels = [0, 1, 2, 3]   # array index of f1 (left), f2 (right), f3 (anterior), "
               "f4 (rear)"),
    "reference": ("[reference]", 'topic = "/your/reference"   # nav_msgs/Odometry or PoseStamped: the path the '
                  "controller tracked"),
}
_STUB_NEEDED_BY = {"state": "every analysis but the audit needs one", "thrust": "identification and replay need one",
                   "reference": "tracking metrics and replay need one"}


def _stub(group: str) -> list[str]:
    """A commented-out table for a role the recording has no topic for: what needs it, and what to fill in."""
    return [f"# no topic in this recording looks like one; {_STUB_NEEDED_BY[group]}. If it is there under another "
            "type or name, fill in and uncomment:"] + [f"# {line}" for line in _STUBS[group]]


def _template(group: str, best: Candidate) -> list[str]:
    """A commented-out table for the best candidate of a role the guess could not fill."""
    role = {"state": "odom"}.get(group, group)
    lines = ["# (not used by the guess; uncomment to use)", f"# [{role}]", f"# topic = {_toml(best.topic)}"]
    if group == "thrust" and best.msgtype in PWM_TYPES:
        lines += ["# channels = [0, 1, 2, 3]   # array index of f1 (left), f2 (right), f3 (anterior), f4 (rear)",
                  f"# pwm = {_PWM_TEMPLATE}   # PWM -> N: fill in your thrusters' curve (one, or 4 tables)"]
    return lines


def write_mapping(proposal: MappingProposal, path: str | Path) -> Path:
    """Write :func:`render_mapping` of ``proposal`` to ``path`` (atomically; only over a mapping fieldkit wrote)."""
    from fieldkit.config import write_text

    return write_text(path, render_mapping(proposal), "mapping file")
