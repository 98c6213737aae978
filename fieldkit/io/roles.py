"""Decoded topic columns -> role signals in the internal frame (DESIGN §2).

Input is what :func:`fieldkit.io.decode.decode_topic` returns (numpy columns
named by dotted ROS field path) plus the topic's log times; output is a
:class:`Signal` with integer-nanosecond times and internal-frame columns.
ENU/FLU (``frame = "enu"``) is converted with :mod:`fieldkit.model.frames`;
``frame = "ned"`` data is already in the internal frame.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from fieldkit.errors import RecordingError
from fieldkit.io.mapping import RoleSpec
from fieldkit.model.frames import wrap_angle, yaw_from_quaternion
from fieldkit.recording.findings import Finding

__all__ = ["Signal", "extract_signal", "topic_times"]

Columns = Mapping[str, np.ndarray]



@dataclass(frozen=True)
class Signal:
    """One role's samples: int64 ns times and internal-frame columns."""

    role: str
    topic: str
    t_ns: np.ndarray
    columns: Mapping[str, np.ndarray]
    time_source: str = "header"
    findings: tuple[Finding, ...] = field(default=())


def topic_times(cols: Columns, log_ns: np.ndarray, spec: RoleSpec) -> tuple[np.ndarray, str, list[Finding]]:
    """Sample times of a topic: the header stamp, or the log time when asked or when stamps are missing."""
    log_ns = np.asarray(log_ns, dtype=np.int64)
    stamp = cols.get("header.stamp", cols.get("timestamp"))  # ROS header, or a Foxglove schema's timestamp
    if spec.time == "log":
        return log_ns, "log", []
    if stamp is None:
        return log_ns, "log", []  # no header: log time is the only clock (e.g. Float32MultiArray)
    stamp = np.asarray(stamp, dtype=np.int64)
    if len(stamp) and np.all(stamp == 0):
        return log_ns, "log", [Finding("warning", "header-stamp-unset", spec.topic,
                                       "every header stamp is 0; using the log time instead")]
    zero = stamp == 0
    if np.any(zero):
        stamp = np.where(zero, log_ns, stamp)
        return stamp, "header", [Finding("warning", "header-stamp-unset", spec.topic,
                                         f"{int(zero.sum())} of {len(stamp)} header stamps are 0; "
                                         "those samples use the log time")]
    return stamp, "header", []


def _element_path(cols: Columns, path: str) -> np.ndarray | None:
    """``poses.0.position.x``: a field of element 0 of an array-of-messages column (``poses``), NaN where empty."""
    parts = path.split(".")
    for k, part in enumerate(parts):
        if part.isdigit() and ".".join(parts[:k]) in cols:
            seq, i, rest = cols[".".join(parts[:k])], int(part), parts[k + 1:]
            out = np.full(len(seq), np.nan)
            for row, items in enumerate(seq):
                if items is None or len(items) <= i:
                    continue
                v: object = items[i]
                for j in range(len(rest)):  # flattened dicts (dotted keys) or nested ones (JSON)
                    if isinstance(v, dict) and ".".join(rest[j:]) in v:
                        v = v[".".join(rest[j:])]
                        break
                    v = v.get(rest[j]) if isinstance(v, dict) else None
                try:
                    out[row] = float(v)  # type: ignore[arg-type]
                except (TypeError, ValueError):
                    pass
            return out
    return None


def _col(cols: Columns, path: str, spec: RoleSpec) -> np.ndarray:
    if path not in cols:
        got = _element_path(cols, path)
        if got is not None:
            return got
        near = sorted(c for c in cols if c.split(".")[0] == path.split(".")[0]) or sorted(cols)
        shown = ", ".join(near[:8]) + (" ..." if len(near) > 8 else "")
        raise RecordingError(f"[{spec.role}] topic {spec.topic} ({spec.msgtype or 'unknown type'}) has no field "
                             f"{path!r}; fields there: {shown or 'none'}")
    return np.asarray(cols[path])


def _float(cols: Columns, path: str, spec: RoleSpec) -> np.ndarray:
    arr = _col(cols, path, spec)
    if arr.dtype == object or arr.ndim != 1:
        raise RecordingError(f"[{spec.role}] field {path!r} of {spec.topic} is not a scalar number per message")
    return arr.astype(float)


def _yaw(cols: Columns, path: str, spec: RoleSpec) -> np.ndarray:
    """Yaw of a quaternion field (``path.x/y/z/w``) or of a scalar angle field [rad]."""
    if f"{path}.w" in cols or _element_path(cols, f"{path}.w") is not None:
        q = [_float(cols, f"{path}.{k}", spec) for k in "xyzw"]
        return yaw_from_quaternion(*q)
    return _float(cols, path, spec)


def _offset(psi: np.ndarray, spec: RoleSpec) -> np.ndarray:
    return wrap_angle(psi + np.radians(spec.yaw_offset_deg)) if spec.yaw_offset_deg else psi


def _paths(spec: RoleSpec, names: tuple[str, ...]) -> dict[str, str]:
    paths = spec.field_paths()
    missing = [n for n in names if n not in paths]
    if missing:
        raise RecordingError(f"[{spec.role}] no default fields for {spec.msgtype or 'this type'} on {spec.topic}; "
                             f"give fields = {{{', '.join(f'{n} = ...' for n in missing)}}} in the mapping")
    return paths


def _pose(cols: Columns, spec: RoleSpec) -> dict[str, np.ndarray]:
    p = _paths(spec, ("x", "y", "yaw"))
    xm, ym, yaw = _float(cols, p["x"], spec), _float(cols, p["y"], spec), _yaw(cols, p["yaw"], spec)
    if spec.position == "geodetic":  # "auto" is settled by the importer before extraction
        return _geodetic_pose(xm, ym, yaw, spec)
    if spec.frame == "enu":
        return {"x": ym, "y": xm, "psi": _offset(wrap_angle(np.pi / 2 - yaw), spec)}
    return {"x": xm, "y": ym, "psi": _offset(wrap_angle(yaw), spec)}


def _geodetic_pose(xm: np.ndarray, ym: np.ndarray, yaw: np.ndarray, spec: RoleSpec) -> dict[str, np.ndarray]:
    """A pose whose position holds degrees: ENU x = longitude, y = latitude (NED the reverse) -> local plane."""
    from fieldkit.io.geodesy import first_valid_origin, geodetic_to_local

    lat, lon = (ym, xm) if spec.frame == "enu" else (xm, ym)
    if np.nanmax(np.abs(lat), initial=0.0) > 90.0 >= np.nanmax(np.abs(lon), initial=0.0):
        lat, lon = lon, lat  # the larger one can only be the longitude
    try:
        lat0, lon0 = first_valid_origin(lat, lon)
        north, east = geodetic_to_local(lat, lon, lat0, lon0)
    except RecordingError as err:
        raise RecordingError(f"[{spec.role}] {spec.topic} (position = 'geodetic'): {err}") from None
    psi = wrap_angle(np.pi / 2 - yaw) if spec.frame == "enu" else wrap_angle(yaw)
    return {"x": north, "y": east, "psi": _offset(psi, spec)}


def _body_twist(cols: Columns, spec: RoleSpec) -> dict[str, np.ndarray]:
    p = _paths(spec, ("u", "v", "r"))
    u, v, r = (_float(cols, p[k], spec) for k in ("u", "v", "r"))
    sign = -1.0 if spec.frame == "enu" else 1.0  # FLU -> FRD flips sway and yaw rate
    return {"u": u, "v": sign * v, "r": sign * r}


def _world_twist(cols: Columns, spec: RoleSpec) -> dict[str, np.ndarray]:
    """World-frame velocity, kept as (vn, ve) and r; rotated to the body frame once the heading is known."""
    p = _paths(spec, ("u", "v", "r"))
    vx, vy, wz = (_float(cols, p[k], spec) for k in ("u", "v", "r"))
    if spec.frame == "enu":
        return {"vn": vy, "ve": vx, "r": -wz}
    return {"vn": vx, "ve": vy, "r": wz}


def _gps(cols: Columns, spec: RoleSpec) -> tuple[dict[str, np.ndarray], list[Finding]]:
    p = _paths(spec, ("lat", "lon"))
    lat, lon = _float(cols, p["lat"], spec), _float(cols, p["lon"], spec)
    ok = np.isfinite(lat) & np.isfinite(lon)
    findings = []
    if "status" in p and p["status"] in cols:
        nofix = np.asarray(cols[p["status"]]).astype(int) < 0
        if np.any(nofix & ok):
            findings.append(Finding("warning", "gps-no-fix", spec.topic,
                                    f"{int((nofix & ok).sum())} fixes have status NO_FIX; dropped"))
        ok &= ~nofix
    if not np.any(ok):
        raise RecordingError(f"[gps] topic {spec.topic} has no valid fix")
    from fieldkit.io.geodesy import geodetic_to_local

    first = int(np.argmax(ok))
    north, east = geodetic_to_local(np.where(ok, lat, np.nan), np.where(ok, lon, np.nan), float(lat[first]),
                                    float(lon[first]))
    north[~ok] = np.nan
    east[~ok] = np.nan
    findings.append(Finding("info", "gps-origin", spec.topic,
                            f"local plane origin at lat {lat[first]:.7f}, lon {lon[first]:.7f} (first fix)"))
    return {"x": north, "y": east, "lat": lat, "lon": lon}, findings


def _heading(cols: Columns, spec: RoleSpec) -> dict[str, np.ndarray]:
    """A heading source: a scalar angle (compass degrees clockwise from north by default; a quaternion field too)."""
    p = _paths(spec, ("yaw",))
    path = p["yaw"]
    quat = f"{path}.w" in cols
    a = _yaw(cols, path, spec)
    if not quat and spec.unit == "deg":
        a = np.radians(a)
    psi = wrap_angle(np.pi / 2 - a) if spec.frame == "enu" else wrap_angle(a)
    return {"psi": _offset(psi, spec)}


def _array(cols: Columns, spec: RoleSpec) -> np.ndarray:
    """(n, k) float array of the thrust field; ragged rows padded with NaN."""
    p = _paths(spec, ("array",))
    arr = _col(cols, p["array"], spec)
    if arr.dtype == object:
        k = max((len(a) for a in arr), default=0)
        out = np.full((len(arr), k), np.nan)
        for i, a in enumerate(arr):
            out[i, :len(a)] = np.asarray(a, float)
        return out
    if not len(arr):  # a topic without messages: no rows, and no values per row to count
        return np.zeros((0, 0))
    return arr.reshape(len(arr), -1).astype(float)


def _thrust(cols: Columns, spec: RoleSpec) -> tuple[dict[str, np.ndarray], list[Finding]]:
    arr = _array(cols, spec)
    k = arr.shape[1]
    if max(spec.channels) >= k and len(arr):
        raise RecordingError(f"[thrust] {spec.topic} has {k} values per message; channels {list(spec.channels)} "
                             "need more (set channels = [i1, i2, i3, i4] in the mapping)")
    out, findings = {}, []
    for j, name in enumerate(("f1", "f2", "f3", "f4")):
        raw = arr[:, spec.channels[j]] if len(arr) else np.zeros(0)
        if spec.pwm is not None:
            table = np.asarray(spec.pwm[j], float)
            outside = (raw < table[0, 0]) | (raw > table[-1, 0])
            if np.any(outside):
                findings.append(Finding("warning", "pwm-out-of-table", spec.topic,
                                        f"{name}: {int(outside.sum())} PWM values outside "
                                        f"[{table[0, 0]:g}, {table[-1, 0]:g}]; clamped to the table ends"))
            raw = np.interp(raw, table[:, 0], table[:, 1])
        out[name] = spec.scale[j] * raw + spec.offset[j]
    return out, findings


def _imu(cols: Columns, spec: RoleSpec) -> dict[str, np.ndarray]:
    p = _paths(spec, ("wz", "ax", "ay"))
    wz, ax, ay = (_float(cols, p[k], spec) for k in ("wz", "ax", "ay"))
    sign = -1.0 if spec.frame == "enu" else 1.0
    out = {"wz": sign * wz, "ax": ax, "ay": sign * ay}
    yaw_path = p.get("yaw")
    if yaw_path and f"{yaw_path}.w" in cols:
        q = np.column_stack([np.asarray(cols[f"{yaw_path}.{c}"], float) for c in "xyzw"])
        norm = np.linalg.norm(q, axis=1)
        if np.any(norm > 0.5):  # an all-zero quaternion means "no orientation" (REP-145)
            yaw = yaw_from_quaternion(*q.T)
            psi = wrap_angle(np.pi / 2 - yaw) if spec.frame == "enu" else wrap_angle(yaw)
            out["psi"] = np.where(norm > 0.5, _offset(psi, spec), np.nan)
    return out


def _wrench(cols: Columns, spec: RoleSpec) -> dict[str, np.ndarray]:
    p = _paths(spec, ("fx", "fy", "tz"))
    fx, fy, tz = (_float(cols, p[k], spec) for k in ("fx", "fy", "tz"))
    sign = -1.0 if spec.frame == "enu" else 1.0
    return {"X": fx, "Y": sign * fy, "N": sign * tz}


def _current(cols: Columns, spec: RoleSpec) -> dict[str, np.ndarray]:
    p = _paths(spec, ("u", "v"))
    cx, cy = _float(cols, p["u"], spec), _float(cols, p["v"], spec)
    return {"uc": cy, "vc": cx} if spec.frame == "enu" else {"uc": cx, "vc": cy}


def _controller(cols: Columns, spec: RoleSpec) -> dict[str, np.ndarray]:
    """First DiagnosticStatus of each message: solve time [ms], status text and controller name."""
    p = _paths(spec, ("status",))
    statuses = _col(cols, p["status"], spec)
    solve, status, name, settings = [], [], [], []
    for entry in statuses:
        first = entry[0] if len(entry) else {}
        values = {kv.get("key"): kv.get("value") for kv in first.get("values", ())}
        try:
            solve.append(float(values.get("solve_ms", "nan")))
        except (TypeError, ValueError):
            solve.append(np.nan)
        status.append(str(values.get("status", first.get("message", ""))))
        name.append(str(values.get("controller", first.get("hardware_id", ""))))
        settings.append(str(values.get("settings", "") or ""))
    return {"solve_ms": np.asarray(solve, float), "status": np.asarray(status, dtype=object),
            "controller": np.asarray(name, dtype=object), "settings": np.asarray(settings, dtype=object)}


def extract_signal(cols: Columns, log_ns: np.ndarray, spec: RoleSpec) -> Signal:
    """The role signal of one decoded topic (internal frame, ns times).

    ``odom``/``reference`` give x, y, psi (+ u, v, r when present), ``pose``
    x, y, psi, ``twist`` u, v, r (body) or vn, ve, r (world), ``gps`` x, y
    (local plane), lat, lon, ``heading`` psi, ``thrust`` f1..f4, ``imu`` wz, ax, ay (+ psi),
    ``disturbance`` X, Y, N, ``current`` uc, vc, ``controller`` solve_ms,
    status, controller.
    """
    t_ns, source, findings = topic_times(cols, log_ns, spec)
    role = spec.role
    extra: list[Finding] = []
    if role in ("odom", "reference"):
        out = _pose(cols, spec)
        paths = spec.field_paths()
        if all(k in paths and (paths[k] in cols) for k in ("u", "v", "r")):
            out.update(_body_twist(cols, spec))
    elif role == "pose":
        out = _pose(cols, spec)
    elif role == "twist":
        out = _body_twist(cols, spec) if spec.velocity_frame == "body" else _world_twist(cols, spec)
    elif role == "gps":
        out, extra = _gps(cols, spec)
    elif role == "heading":
        out = _heading(cols, spec)
    elif role == "thrust":
        out, extra = _thrust(cols, spec)
    elif role == "imu":
        out = _imu(cols, spec)
    elif role == "disturbance":
        out = _wrench(cols, spec)
    elif role == "current":
        out = _current(cols, spec)
    else:
        out = _controller(cols, spec)
    n = len(t_ns)
    bad = [k for k, v in out.items() if len(v) != n]
    if bad:
        raise RecordingError(f"[{role}] {spec.topic}: columns {bad} do not match the {n} message times")
    return Signal(role, spec.topic, np.asarray(t_ns, np.int64), out, source, tuple(findings + extra))
