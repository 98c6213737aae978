"""The vessel state from role signals: which source gives x, y, psi and u, v, r, and is it plausible.

:func:`assess_topic` looks at the decoded data of a state candidate (does its
position hold degrees? is its twist usable?) for the guesser and the mapping
assistant. :func:`build_state` assembles the state table: position and
heading from the odometry, pose or GPS (+ heading source), velocities from
the twist unless it is zero, constant or NaN while the pose moves (or the
mapping says otherwise), and adds plausibility findings — geodetic positions,
an unusable twist, a heading off the course over ground by ±90°/180°,
motion beyond a surface vessel's. It returns which source gave u, v and r.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from fieldkit.errors import RecordingError
from fieldkit.io import plausibility as pl
from fieldkit.io.guess import Assessment
from fieldkit.io.mapping import RoleSpec, TopicMapping
from fieldkit.io.roles import Signal, extract_signal
from fieldkit.model.frames import world_to_body
from fieldkit.recording.align import default_max_gap, resample
from fieldkit.recording.columns import STATE_COLUMNS
from fieldkit.recording.findings import Finding
from fieldkit.recording.table import Columns

__all__ = ["assess_topic", "settle_position", "build_state", "derive_velocity", "state_source_lines"]

_STATE_ROLES = ("odom", "pose", "gps")


def _frame_id(cols: Mapping[str, np.ndarray]) -> str:
    ids = cols.get("header.frame_id", cols.get("frame_id"))
    return str(ids[0]) if ids is not None and len(ids) else ""


def assess_topic(cols: Mapping[str, np.ndarray], log_ns: np.ndarray, spec: RoleSpec) -> Assessment:
    """What the data of a state candidate says: geodetic-looking positions, an unusable twist."""
    metric = replace(spec, position="metric", guessed=True)
    try:
        sig = extract_signal(cols, log_ns, metric)
    except (RecordingError, ValueError, TypeError):  # not a pose after all: nothing to say about it
        return Assessment()
    x, y = sig.columns["x"], sig.columns["y"]
    rx, ry = (y, x) if metric.frame == "enu" else (x, y)  # as written in the message
    geo = pl.looks_geodetic(rx, ry, _frame_id(cols), (sig.t_ns - sig.t_ns[0]) * 1e-9 if len(sig.t_ns) else None)
    if geo:
        try:
            sig = extract_signal(cols, log_ns, replace(metric, position="geodetic"))
        except RecordingError:
            return Assessment(geodetic=geo)
    twist = None
    if all(k in sig.columns for k in ("u", "v", "r")):
        t = (sig.t_ns - sig.t_ns[0]) * 1e-9 if len(sig.t_ns) else np.zeros(0)
        track = pl.Track.of(t, sig.columns["x"], sig.columns["y"])
        if pl.pose_moves(track):
            twist = pl.twist_unusable(sig.columns["u"], sig.columns["v"], sig.columns["r"], pl.median_speed(track))
    return Assessment(geodetic=geo, twist=twist)


def settle_position(spec: RoleSpec, assessment: Assessment | None, findings: list[Finding]) -> RoleSpec:
    """Resolve ``position = "auto"``: geodetic when the data looks like degrees (with a finding)."""
    if assessment is None or not assessment.geodetic:
        return spec
    if spec.position == "metric":
        findings.append(Finding("warning", "geodetic-position", spec.topic,
                                f"positions look like latitude/longitude in degrees ({assessment.geodetic}) but the "
                                f"mapping says position = \"metric\" for [{spec.role}]; likely fix: position = "
                                "\"geodetic\", or map a metric odometry"))
        return spec
    if spec.position == "auto" or spec.guessed:
        findings.append(Finding("warning", "geodetic-position", spec.topic,
                                f"positions hold latitude/longitude in degrees, not metres ({assessment.geodetic}); "
                                "converted through the local plane at the first fix (position = \"geodetic\"). "
                                "Likely fix: map a metric odometry if the boat has one"))
        return replace(spec, position="geodetic")
    return spec


def derive_velocity(t_s: np.ndarray, x: np.ndarray, y: np.ndarray, psi: np.ndarray) -> dict[str, np.ndarray]:
    """Body velocities and yaw rate by central differences of the pose (for sources without a usable twist)."""
    if len(t_s) < 3:
        nan = np.full(len(t_s), np.nan)
        return {"u": nan, "v": nan.copy(), "r": nan.copy()}
    with np.errstate(divide="ignore", invalid="ignore"):  # repeated stamps of a damaged bag give NaN, not noise
        vn, ve = np.gradient(x, t_s), np.gradient(y, t_s)
        u, v = world_to_body(vn, ve, psi)
        return {"u": u, "v": v, "r": np.gradient(np.unwrap(psi), t_s)}


def _heading(signals: Mapping[str, Signal], base: Signal, t: np.ndarray, t0_ns: int,
             cols: dict[str, np.ndarray], findings: list[Finding]) -> str:
    """Heading of a GPS-only state: a heading source, the IMU orientation, else the course over ground."""
    for role, what in (("heading", "heading source"), ("imu", "IMU orientation")):
        sig = signals.get(role)
        if sig is not None and "psi" in sig.columns and np.isfinite(sig.columns["psi"]).any():
            t_h = (sig.t_ns - t0_ns) * 1e-9
            cols["psi"], _ = resample(t_h, sig.columns["psi"], t, default_max_gap(t_h), angle=True)
            findings.append(Finding("info", "state-from-gps", base.topic,
                                    f"position from GPS, heading from the {what} ({sig.topic})"))
            return sig.topic
    vx, vy = pl.windowed_velocity(t, cols["x"], cols["y"])
    moving = np.hypot(vx, vy) > pl.Limits().moving_mps
    course = np.where(moving, np.arctan2(vy, vx), np.nan)
    if np.any(moving):  # hold the last course through slow stretches (the heading of a drifting boat is unknown)
        idx = np.where(moving, np.arange(len(t)), 0)
        np.maximum.accumulate(idx, out=idx)
        first = int(np.argmax(moving))
        course = np.where(np.arange(len(t)) >= first, course[idx], np.nan)
        course[:first] = course[first]
    cols["psi"] = course
    findings.append(Finding("warning", "state-from-gps", base.topic,
                            "position from GPS; no heading source or IMU orientation, so the heading is the course "
                            "over ground (sideslip unseen, held while slower than "
                            f"{pl.Limits().moving_mps:g} m/s); map a [heading] topic if the boat has a compass"))
    return f"{base.topic} (course over ground)"


def _mode(used: TopicMapping, base: Signal) -> str:
    for role in (base.role, "twist"):
        spec = used.get(role)
        if spec is not None and spec.velocity != "auto":
            return spec.velocity
    return "auto"


def build_state(signals: Mapping[str, Signal], used: TopicMapping, t0_ns: int,
                findings: list[Finding]) -> tuple[Columns | None, dict[str, str]]:
    """The state table and which source gave each of x, y, psi, u, v, r (topic and how)."""
    base = next((signals[r] for r in _STATE_ROLES if r in signals), None)
    if base is None:
        return None, {}
    t = (base.t_ns - t0_ns) * 1e-9
    cols = {k: np.asarray(v, float) for k, v in base.columns.items() if k in STATE_COLUMNS}
    source = {"x": base.topic, "y": base.topic, "psi": base.topic}
    if base.role == "gps":
        source["psi"] = _heading(signals, base, t, t0_ns, cols, findings)
    track = pl.Track.of(t, cols["x"], cols["y"])
    moves = pl.pose_moves(track)
    mode = _mode(used, base)
    own: dict[str, np.ndarray] = {k: cols.pop(k) for k in ("u", "v", "r") if k in cols}
    twist = signals.get("twist")
    twist_spec = used.get("twist")
    options: list[tuple[str, dict[str, np.ndarray]]] = []
    if twist is not None and twist_spec is not None and not twist_spec.guessed:
        options.append((f"{twist.topic} (twist)", _resampled(twist, t, t0_ns, cols["psi"])))
    if own:
        options.append((f"{base.topic} (twist)", own))
    if twist is not None and not (twist_spec is not None and not twist_spec.guessed):
        options.append((f"{twist.topic} (twist)", _resampled(twist, t, t0_ns, cols["psi"])))
    chosen: tuple[str, dict[str, np.ndarray]] | None = None
    speed = pl.median_speed(track) if moves else None
    if mode != "pose":
        for name, got in options:
            why = pl.twist_unusable(got.get("u", np.zeros(0)), got.get("v", np.zeros(0)),
                                    got.get("r", np.zeros(0)), speed) if moves and mode == "auto" else None
            if why is None:
                chosen = (name, got)
                break
            findings.append(Finding("warning", "twist-implausible", name.split(" ")[0],
                                    f"the twist {why} while the pose moves; u, v, r are derived from the pose "
                                    "instead (likely fix: none needed; set velocity = \"twist\" in the mapping to "
                                    "keep the twist, or map the topic that carries the real velocity)"))
    if chosen is not None:
        cols.update({k: v for k, v in chosen[1].items() if k in ("u", "v", "r")})
        source.update({k: chosen[0] for k in chosen[1] if k in ("u", "v", "r")})
    lacking = [k for k in ("u", "v", "r") if k not in cols]
    if lacking:
        derived = derive_velocity(t, cols["x"], cols["y"], cols["psi"])
        cols.update({k: derived[k] for k in lacking})
        source.update({k: f"{base.topic} (pose derivative)" for k in lacking})
        why = "velocity = \"pose\" in the mapping" if mode == "pose" else (
            "no usable twist" if options else "no twist mapped")
        findings.append(Finding("info", "derived-velocity", base.topic,
                                f"{', '.join(lacking)} derived by differentiating the pose ({why})"))
    _plausibility(base.topic, base.role, track, cols, findings)
    return Columns(t, {k: cols[k] for k in STATE_COLUMNS}), source


def _resampled(twist: Signal, t: np.ndarray, t0_ns: int, psi: np.ndarray) -> dict[str, np.ndarray]:
    t_tw = (twist.t_ns - t0_ns) * 1e-9
    gap = default_max_gap(t_tw)
    got = {k: resample(t_tw, np.asarray(v, float), t, gap)[0] for k, v in twist.columns.items()}
    if "vn" in got:
        got["u"], got["v"] = world_to_body(got.pop("vn"), got.pop("ve"), psi)
    return got


def _plausibility(topic: str, role: str, track: pl.Track, cols: Mapping[str, np.ndarray],
                  findings: list[Finding]) -> None:
    off = pl.heading_offset(track, cols["psi"])
    if off is not None:
        offset, why = off
        where = "[heading]" if role == "gps" else f"[{role}]"
        fix = (f"yaw_offset_deg = {int(90 * round(np.degrees(offset) / 90)) or 180} in {where}"
               if np.isfinite(offset) else f"frame = \"ned\" (or \"enu\") in {where}")
        findings.append(Finding("warning", "heading-offset", topic, f"{why}; likely fix: {fix}"))
    for why in pl.implausible_motion(track, cols.get("u"), cols.get("r")):
        findings.append(Finding("warning", "implausible-motion", topic, why))


def state_source_lines(sources: Mapping[str, str]) -> list[str]:
    """``state x, y <- /topic`` lines: which source gave each state column (grouped, in state order)."""
    groups: dict[str, list[str]] = {}
    for k in STATE_COLUMNS:
        if k in sources:
            groups.setdefault(sources[k], []).append(k)
    return [f"state {', '.join(ks)} <- {src}" for src, ks in groups.items()]
