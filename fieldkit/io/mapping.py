"""Topic mapping: which topic and field of a recording feeds which role.

A mapping is a TOML file with one table per role, plus defaults for the frame
convention and the time source::

    frame = "enu"          # "enu" (REP-103: map ENU, base_link FLU; default) or "ned" (= internal frame)
    time = "header"        # "header" (default; log time when a message has no header) or "log"

    [odom]                 # nav_msgs/Odometry; or [pose] + [twist], or [gps]
    topic = "/vessel/odom"

    [thrust]
    topic = "/mavros/rc/out"           # mavros_msgs/RCOut
    field = "channels"                 # the array field (default: "data" / "channels")
    channels = [0, 1, 2, 3]            # array index of f1, f2, f3, f4
    pwm = [[1100, -6.0], [1500, 0.0], [1900, 6.0]]   # PWM -> force [N]; one table or one per channel
    # or: scale = [1, 1, 1, 1]; offset = 0.0      (f = scale * value + offset)

Roles: ``odom`` (pose + body twist), ``pose``, ``twist`` (``velocity_frame =
"body"`` or ``"world"``), ``gps`` (NavSatFix, converted to a local plane),
``heading`` (a compass Float64 in degrees clockwise from north by default,
``unit = "rad"``, ``frame = "enu"`` for a counter-clockwise yaw from east;
an orientation comes from the ``imu`` role), ``thrust``, ``reference``, ``imu``, ``disturbance`` (WrenchStamped, body),
``current`` (TwistStamped, world) and ``controller`` (DiagnosticArray). Any
role can override field paths with ``fields = {x = "...", yaw = "..."}``
(names per kind below; ``yaw`` may name a quaternion or an angle in rad), and
set its own ``frame`` and ``time``. State roles take ``position =
"geodetic"`` (a pose holding longitude/latitude in degrees), ``velocity =
"auto" | "twist" | "pose"`` (where u, v, r come from) and ``yaw_offset_deg``.

Without a mapping, :func:`fieldkit.io.guess.guess_mapping` picks roles from the message types
(and topic names) and says what it guessed.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

from fieldkit.config import read_toml
from fieldkit.errors import ConfigError

__all__ = ["ROLES", "RoleSpec", "TopicMapping", "load_mapping", "default_fields",
           "FIELD_NAMES"]

ROLES: tuple[str, ...] = ("odom", "pose", "twist", "gps", "heading", "thrust", "reference", "imu",
                          "disturbance", "current", "controller")
POSITIONS = ("auto", "metric", "geodetic")
VELOCITIES = ("auto", "twist", "pose")
FRAMES = ("enu", "ned")
TIME_SOURCES = ("header", "log")

_POSE = {"x": "position.x", "y": "position.y", "yaw": "orientation"}
_TWIST = {"u": "linear.x", "v": "linear.y", "r": "angular.z"}


def _pre(prefix: str, fields_: Mapping[str, str]) -> dict[str, str]:
    return {k: f"{prefix}{v}" for k, v in fields_.items()}


#: Default field paths per message type (keys: canonical field names of the role kind).
_TYPE_FIELDS: dict[str, dict[str, str]] = {
    "nav_msgs/msg/Odometry": {**_pre("pose.pose.", _POSE), **_pre("twist.twist.", _TWIST)},
    "geometry_msgs/msg/PoseStamped": _pre("pose.", _POSE),
    "geometry_msgs/msg/PoseWithCovarianceStamped": _pre("pose.pose.", _POSE),
    "geometry_msgs/msg/Pose": dict(_POSE),
    "geometry_msgs/msg/Pose2D": {"x": "x", "y": "y", "yaw": "theta"},
    "foxglove.PoseInFrame": {"x": "pose.position.x", "y": "pose.position.y", "yaw": "pose.orientation"},
    "foxglove.PosesInFrame": {"x": "poses.0.position.x", "y": "poses.0.position.y", "yaw": "poses.0.orientation"},
    "foxglove.LocationFix": {"lat": "latitude", "lon": "longitude"},
    "std_msgs/msg/Float64": {"yaw": "data"},
    "std_msgs/msg/Float32": {"yaw": "data"},
    "geometry_msgs/msg/TwistStamped": _pre("twist.", _TWIST),
    "geometry_msgs/msg/TwistWithCovarianceStamped": _pre("twist.twist.", _TWIST),
    "geometry_msgs/msg/Twist": dict(_TWIST),
    "sensor_msgs/msg/Imu": {"yaw": "orientation", "wz": "angular_velocity.z", "ax": "linear_acceleration.x",
                            "ay": "linear_acceleration.y"},
    "sensor_msgs/msg/NavSatFix": {"lat": "latitude", "lon": "longitude", "status": "status.status"},
    "geometry_msgs/msg/WrenchStamped": {"fx": "wrench.force.x", "fy": "wrench.force.y", "tz": "wrench.torque.z"},
    "geometry_msgs/msg/Wrench": {"fx": "force.x", "fy": "force.y", "tz": "torque.z"},
    "std_msgs/msg/Float32MultiArray": {"array": "data"},
    "std_msgs/msg/Float64MultiArray": {"array": "data"},
    "mavros_msgs/msg/RCOut": {"array": "channels"},
    "mavros_msgs/msg/ActuatorControl": {"array": "controls"},
    "diagnostic_msgs/msg/DiagnosticArray": {"status": "status"},
}

#: Canonical field names each role needs.
FIELD_NAMES: dict[str, tuple[str, ...]] = {
    "odom": ("x", "y", "yaw", "u", "v", "r"),
    "reference": ("x", "y", "yaw", "u", "v", "r"),
    "pose": ("x", "y", "yaw"),
    "twist": ("u", "v", "r"),
    "gps": ("lat", "lon"),
    "heading": ("yaw",),
    "imu": ("wz", "ax", "ay"),
    "disturbance": ("fx", "fy", "tz"),
    "current": ("u", "v"),
    "thrust": ("array",),
    "controller": ("status",),
}

_KEYS = {"topic", "frame", "time", "fields", "velocity_frame", "field", "channels", "scale", "offset", "pwm",
         "position", "velocity", "yaw_offset_deg", "unit"}
_THRUST_ONLY = {"field", "channels", "scale", "offset", "pwm"}
_ONLY = {"position": ("odom", "pose", "reference"), "velocity": ("odom", "pose", "gps", "twist"),
         "yaw_offset_deg": ("odom", "pose", "reference", "heading", "imu"), "unit": ("heading",)}


def default_fields(msgtype: str) -> dict[str, str]:
    """Default field paths for ``msgtype`` (empty when the type is unknown)."""
    return dict(_TYPE_FIELDS.get(msgtype, {}))


#: the largest magnitude of a thrust scale, offset or PWM table entry (N per unit, N, PWM units)
MAX_NUMBER = 1e9
#: the largest array index of a thrust channel
MAX_CHANNEL = 1 << 16


def _number(v: Any, what: str) -> float:
    """``v`` as a finite float of magnitude at most :data:`MAX_NUMBER` (``what`` names it in the error)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{what} must be a number, got {v!r}")
    if isinstance(v, int) and abs(v) > MAX_NUMBER:
        raise ConfigError(f"{what} must be a finite number within ±{MAX_NUMBER:g}, got an integer of {len(str(abs(v)))} digits")
    if not math.isfinite(v) or abs(v) > MAX_NUMBER:
        raise ConfigError(f"{what} must be a finite number within ±{MAX_NUMBER:g}, got {v!r}")
    return float(v)


def _floats4(value: Any, name: str, role: str) -> tuple[float, ...]:
    vals = [value] * 4 if isinstance(value, (int, float)) and not isinstance(value, bool) else value
    if not isinstance(vals, list) or len(vals) != 4:
        raise ConfigError(f"[{role}] {name} must be a number or a list of 4 numbers (f1..f4), got {str(value)[:80]}")
    return tuple(_number(v, f"[{role}] {name}") for v in vals)


def _pwm_table(table: Any, role: str) -> tuple[tuple[float, float], ...]:
    ok = isinstance(table, list) and len(table) >= 2 and all(isinstance(p, list) and len(p) == 2 for p in table)
    if not ok:
        raise ConfigError(f"[{role}] pwm must be a list of at least 2 [pwm, force] pairs "
                          f"(or 4 such lists, one per thruster), got {str(table)[:80]}")
    pairs = tuple((_number(a, f"[{role}] pwm value"), _number(b, f"[{role}] pwm force")) for a, b in table)
    xs = [p[0] for p in pairs]
    if any(b <= a for a, b in zip(xs, xs[1:])):
        raise ConfigError(f"[{role}] pwm values must increase strictly, got {xs}")
    return pairs


@dataclass(frozen=True)
class RoleSpec:
    """Where one role comes from.

    Attributes:
        role: One of :data:`ROLES`.
        topic: Topic name.
        frame: ``"enu"`` (ENU world / FLU body) or ``"ned"`` (the internal frame).
        time: ``"header"`` (header stamp, log time if the message has none) or ``"log"``.
        fields: Field-path overrides by canonical name (see :data:`FIELD_NAMES`).
        velocity_frame: For ``twist``: ``"body"`` or ``"world"`` velocities.
        channels: For ``thrust``: array index of f1..f4.
        scale, offset: For ``thrust``: ``f = scale * value + offset`` per channel.
        pwm: For ``thrust``: per-channel PWM -> force tables (interpolated
            linearly, clamped at the ends), or ``None``.
        position: For ``odom``/``pose``/``reference``: ``"metric"`` (metres),
            ``"geodetic"`` (x = longitude, y = latitude in degrees for ENU, the
            reverse for NED; converted to the local plane at the first fix) or
            ``"auto"`` (geodetic when the values look like degrees, with a finding).
        velocity: For the state role (and ``twist``): where u, v, r come from —
            ``"auto"`` (the twist, unless it is zero/constant/NaN while the pose
            moves, then the pose), ``"twist"`` (always the twist) or ``"pose"``
            (always differentiate the pose).
        yaw_offset_deg: Added to the heading after the frame conversion
            (clockwise, degrees), for a sensor mounted rotated.
        unit: For ``heading``: ``"deg"`` (default) or ``"rad"``.
        msgtype: Message type, when known (filled from the recording).
        guessed: Whether :func:`fieldkit.io.guess.guess_mapping` chose this role.
    """

    role: str
    topic: str
    frame: str = "enu"
    time: str = "header"
    fields: Mapping[str, str] = field(default_factory=dict)
    velocity_frame: str = "body"
    channels: tuple[int, ...] = (0, 1, 2, 3)
    scale: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    offset: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    pwm: tuple[tuple[tuple[float, float], ...], ...] | None = None
    position: str = "auto"
    velocity: str = "auto"
    yaw_offset_deg: float = 0.0
    unit: str = "deg"
    msgtype: str = ""
    guessed: bool = False

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ConfigError(f"unknown role {self.role!r}; choose one of: {', '.join(ROLES)}")
        if not isinstance(self.topic, str) or not self.topic:
            raise ConfigError(f"[{self.role}] topic must be a non-empty string")
        if self.frame not in FRAMES:
            raise ConfigError(f"[{self.role}] frame must be one of {', '.join(FRAMES)}, got {self.frame!r}")
        if self.time not in TIME_SOURCES:
            raise ConfigError(f"[{self.role}] time must be one of {', '.join(TIME_SOURCES)}, got {self.time!r}")
        if self.velocity_frame not in ("body", "world"):
            raise ConfigError(f"[{self.role}] velocity_frame must be 'body' or 'world', got {self.velocity_frame!r}")
        if self.position not in POSITIONS:
            raise ConfigError(f"[{self.role}] position must be one of {', '.join(POSITIONS)}, got {self.position!r}")
        if self.velocity not in VELOCITIES:
            raise ConfigError(f"[{self.role}] velocity must be one of {', '.join(VELOCITIES)}, got {self.velocity!r}")
        if self.unit not in ("deg", "rad"):
            raise ConfigError(f"[{self.role}] unit must be 'deg' or 'rad', got {self.unit!r}")
        off = self.yaw_offset_deg
        if isinstance(off, bool) or not isinstance(off, (int, float)) or not math.isfinite(off):
            raise ConfigError(f"[{self.role}] yaw_offset_deg must be a finite number of degrees, got {off!r}")
        object.__setattr__(self, "yaw_offset_deg", float(off))
        if len(self.channels) != 4 or not all(type(c) is int and 0 <= c < MAX_CHANNEL for c in self.channels):
            raise ConfigError(f"[{self.role}] channels must be 4 array indices in 0..{MAX_CHANNEL - 1}, "
                              f"got {str(list(self.channels))[:80]}")
        object.__setattr__(self, "fields", MappingProxyType(dict(self.fields)))

    def field_paths(self) -> dict[str, str]:
        """Canonical name -> field path: type defaults overridden by :attr:`fields`."""
        return {**default_fields(self.msgtype), **self.fields}

    def describe(self) -> str:
        how = "guessed" if self.guessed else "mapped"
        extra = "" if self.role in ("thrust", "controller") else f", {self.frame}"
        extra += ", pwm table" if self.pwm else ""
        extra += ", geodetic" if self.position == "geodetic" else ""
        extra += f", velocity from {self.velocity}" if self.velocity != "auto" else ""
        extra += f", yaw offset {self.yaw_offset_deg:+g}°" if self.yaw_offset_deg else ""
        return f"{self.role:<11} <- {self.topic} ({self.msgtype or 'type unknown'}{extra}; {how})"


def _role_from_dict(role: str, d: Mapping[str, Any], frame: str, time: str) -> RoleSpec:
    if isinstance(d, str):
        d = {"topic": d}
    if not isinstance(d, Mapping):
        raise ConfigError(f"[{role}] must be a table with at least 'topic'")
    unknown = set(d) - _KEYS
    if unknown:
        raise ConfigError(f"[{role}] unknown key(s) {', '.join(sorted(unknown))}; allowed: {', '.join(sorted(_KEYS))}")
    if role != "thrust" and set(d) & _THRUST_ONLY:
        raise ConfigError(f"[{role}] keys {', '.join(sorted(set(d) & _THRUST_ONLY))} only apply to [thrust]")
    for key, roles_ in _ONLY.items():
        if key in d and role not in roles_:
            raise ConfigError(f"[{role}] key {key!r} only applies to [{'], ['.join(roles_)}]")
    if "topic" not in d:
        raise ConfigError(f"[{role}] needs a 'topic'")
    fields_ = d.get("fields", {})
    if not isinstance(fields_, Mapping):
        raise ConfigError(f"[{role}] fields must be a table of names to field paths (strings), got {str(fields_)[:80]}")
    fields_ = dict(fields_)
    if not all(isinstance(k, str) and isinstance(v, str) for k, v in fields_.items()):
        raise ConfigError(f"[{role}] fields must map names to field paths (strings), got {str(fields_)[:80]}")
    allowed = set(FIELD_NAMES[role]) | {"yaw"}
    if set(fields_) - allowed:
        raise ConfigError(f"[{role}] unknown field name(s) {', '.join(sorted(set(fields_) - allowed))}; "
                          f"allowed: {', '.join(sorted(allowed))}")
    kw: dict[str, Any] = {}
    if role == "thrust":
        if "field" in d:
            fields_["array"] = str(d["field"])
        if "channels" in d:
            ch = d["channels"]
            if not isinstance(ch, list):
                raise ConfigError(f"[thrust] channels must be a list of 4 indices, got {ch!r}")
            kw["channels"] = tuple(ch)
        kw["scale"] = _floats4(d.get("scale", 1.0), "scale", role)
        kw["offset"] = _floats4(d.get("offset", 0.0), "offset", role)
        if "pwm" in d:
            pwm = d["pwm"]
            # one table [[pwm, force], ...] for all thrusters, or 4 of them (one more level of nesting)
            per_channel = (isinstance(pwm, list) and bool(pwm) and isinstance(pwm[0], list) and bool(pwm[0])
                           and isinstance(pwm[0][0], list))
            tables = [_pwm_table(t, role) for t in pwm] if per_channel else [_pwm_table(pwm, role)] * 4
            if len(tables) != 4:
                raise ConfigError(f"[thrust] pwm needs one table or 4 tables (f1..f4), got {len(tables)}")
            kw["pwm"] = tuple(tables)
    for key in ("position", "velocity", "unit"):
        if key in d:
            kw[key] = str(d[key])
    if "yaw_offset_deg" in d:
        off = d["yaw_offset_deg"]
        if isinstance(off, int) and not isinstance(off, bool) and abs(off) > MAX_NUMBER:
            raise ConfigError(f"[{role}] yaw_offset_deg must be a finite number of degrees, got an integer of "
                              f"{len(str(abs(off)))} digits")
        kw["yaw_offset_deg"] = off
    default_frame = "ned" if role == "heading" else frame  # a compass heading: clockwise from north
    return RoleSpec(role=role, topic=d["topic"], frame=str(d.get("frame", default_frame)),
                    time=str(d.get("time", time)), fields=fields_, velocity_frame=str(d.get("velocity_frame", "body")),
                    **kw)


@dataclass(frozen=True)
class TopicMapping:
    """Role -> :class:`RoleSpec`, plus the file-wide defaults and notes from guessing."""

    roles: Mapping[str, RoleSpec] = field(default_factory=dict)
    frame: str = "enu"
    time: str = "header"
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.frame not in FRAMES:
            raise ConfigError(f"mapping frame must be one of {', '.join(FRAMES)}, got {self.frame!r}")
        if self.time not in TIME_SOURCES:
            raise ConfigError(f"mapping time must be one of {', '.join(TIME_SOURCES)}, got {self.time!r}")
        object.__setattr__(self, "roles", MappingProxyType(dict(self.roles)))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TopicMapping:
        """Build from the parsed TOML (see the module docstring)."""
        frame, time = str(data.get("frame", "enu")), str(data.get("time", "header"))
        unknown = set(data) - set(ROLES) - {"frame", "time"}
        if unknown:
            raise ConfigError(f"mapping: unknown table(s) or key(s) {', '.join(sorted(unknown))}; "
                              f"roles are: {', '.join(ROLES)}")
        roles = {r: _role_from_dict(r, data[r], frame, time) for r in ROLES if r in data}
        return cls(roles, frame=frame, time=time)

    def get(self, role: str) -> RoleSpec | None:
        return self.roles.get(role)

    def topics(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(s.topic for s in self.roles.values()))

    def with_role(self, role: str, topic: str | RoleSpec, *, clear: Iterable[str] = ()) -> TopicMapping:
        """A mapping with ``role`` set (a topic name keeps this mapping's defaults); roles in ``clear`` dropped."""
        spec = topic if isinstance(topic, RoleSpec) else RoleSpec(role, topic, frame=self.frame, time=self.time)
        roles = {r: s for r, s in self.roles.items() if r not in set(clear)}
        roles[role] = spec
        return replace(self, roles=roles)

    def with_overrides(self, **topics: str | None) -> TopicMapping:
        """Set single roles to topics (the CLI's ``--odom``, ``--pose``, ... flags); ``None`` values are ignored.

        ``odom`` replaces a mapped ``pose``/``gps``; ``pose`` replaces ``odom``/``gps``.
        """
        clears = {"odom": ("pose", "gps"), "pose": ("odom", "gps"), "gps": ("odom", "pose")}
        out = self
        for role, topic in topics.items():
            if topic is not None:
                out = out.with_role(role, topic, clear=clears.get(role, ()))
        return out

    def with_types(self, types: Mapping[str, str]) -> TopicMapping:
        """Fill each role's ``msgtype`` from ``types`` (topic -> type)."""
        return replace(self, roles={r: replace(s, msgtype=types.get(s.topic, s.msgtype))
                                    for r, s in self.roles.items()})

    def describe(self) -> list[str]:
        return [s.describe() for s in self.roles.values()] + list(self.notes)


def load_mapping(path: str | Path) -> TopicMapping:
    """Read a mapping TOML file.

    Raises:
        ConfigError: the path is not a regular file (a pipe or a device would block or never end),
            is not valid TOML, or holds an invalid mapping (the message names the key).
    """
    p = Path(path)
    if p.exists() and not p.is_file():
        raise ConfigError(f"mapping file {p} is not a regular file (a directory, pipe or device)")
    data = read_toml(p, "mapping file")
    return TopicMapping.from_dict(data)
