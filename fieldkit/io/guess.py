"""Guess a topic mapping: every candidate topic per role, scored, with the reasons.

:func:`rank_candidates` scores each topic that could feed a role from its
message type, its name, its message count and — when the importer has looked
at the data — its plausibility (:mod:`fieldkit.io.plausibility`): a pose that
holds degrees loses to any metric pose, an odometry whose twist is all zero
ranks below one with a real twist. :func:`guess_mapping` takes the best
candidate per role; ``fieldkit map`` prints the whole ranking.

Scores (higher wins; ties go to the busier topic, then the name):

* +10 an Odometry for the state (pose and twist in one), +4 the topic of
  DESIGN §8 (what fieldkit's writers produce), +2 a telling name, +1 has messages;
* −20 geodetic-looking positions (only a geodetic source, NavSatFix, is
  below every metric candidate: it starts at −5), −1 an unusable twist.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from fieldkit.io import layout
from fieldkit.io.mapping import RoleSpec, TopicMapping

__all__ = ["Candidate", "Assessment", "rank_candidates", "guess_mapping", "state_candidates",
           "ODOM_TYPES", "POSE_TYPES", "GPS_TYPES", "PWM_TYPES"]

ODOM_TYPES = ("nav_msgs/msg/Odometry",)
POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped",
              "geometry_msgs/msg/Pose2D", "foxglove.PoseInFrame", "foxglove.PosesInFrame")
GPS_TYPES = ("sensor_msgs/msg/NavSatFix", "foxglove.LocationFix")
TWIST_TYPES = ("geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/TwistWithCovarianceStamped")
ARRAY_TYPES = ("std_msgs/msg/Float32MultiArray", "std_msgs/msg/Float64MultiArray")
HEADING_TYPES = ("std_msgs/msg/Float64", "std_msgs/msg/Float32")
PWM_TYPES = ("mavros_msgs/msg/RCOut", "mavros_msgs/msg/ActuatorControl")
_REF_WORDS = ("reference", "ref", "setpoint", "target", "goal", "desired", "plan")
_THRUST_WORDS = ("thrust", "motor", "actuator", "propeller", "esc", "cmd", "command")
_HEADING_WORDS = ("compass", "hdg", "heading", "yaw")
_WORLD_WORDS = {"local", "world", "map", "enu", "ned", "global", "gps"}  # gps_vel: ENU velocity


@dataclass(frozen=True)
class Assessment:
    """What the data of one topic says about it (from :mod:`fieldkit.io.plausibility`).

    Attributes:
        geodetic: Why its positions look like degrees, or ``None``.
        twist: Why its twist cannot be the boat's velocity, or ``None``.
    """

    geodetic: str | None = None
    twist: str | None = None


@dataclass(frozen=True)
class Candidate:
    """One topic that could feed a role, its score and why."""

    role: str
    topic: str
    msgtype: str
    count: int
    score: int
    why: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict[str, Any]:
        return {"role": self.role, "topic": self.topic, "msgtype": self.msgtype, "count": self.count,
                "score": self.score, "why": list(self.why)}


def _words(topic: str) -> set[str]:
    return set(topic.lower().replace("-", "_").replace("/", "_").split("_")) - {""}


def _candidate(role: str, chan: tuple[str, str, int], prefer: str, words: Iterable[str], base: int = 0,
               why: Iterable[str] = (), assessed: Mapping[str, Assessment] | None = None) -> Candidate:
    topic, msgtype, count = chan
    score, reasons = base, list(why)
    if prefer and topic == prefer:
        score += 4
        reasons.append("the topic fieldkit's writers use (+4)")
    hit = sorted(_words(topic) & set(words))
    if hit:
        score += 2
        reasons.append(f"name says {', '.join(hit)} (+2)")
    if count > 0:
        score += 1
        reasons.append(f"{count} messages (+1)")
    else:
        reasons.append("no messages")
    a = (assessed or {}).get(topic)
    if a is not None and a.geodetic and role in ("odom", "pose", "state"):
        score -= 20
        reasons.append(f"positions look geodetic: {a.geodetic} (-20; converted through the local plane)")
    if a is not None and a.twist and role in ("odom", "state"):
        score -= 1
        reasons.append(f"twist unusable: {a.twist} (-1; u, v, r derived from the pose)")
    return Candidate(role, topic, msgtype, count, score, tuple(reasons))


def _ranked(cands: list[Candidate]) -> tuple[Candidate, ...]:
    return tuple(sorted(cands, key=lambda c: (c.score, c.count, c.topic), reverse=True))


def state_candidates(channels: Iterable[Any]) -> list[tuple[str, str, int]]:
    """(topic, type, count) of every topic that could be the vessel state (odometry or pose, not a reference)."""
    return [(c.topic, c.msgtype, int(c.count)) for c in channels
            if c.msgtype in ODOM_TYPES + POSE_TYPES and not (_words(c.topic) & set(_REF_WORDS))]


def rank_candidates(channels: Iterable[Any],
                    assessed: Mapping[str, Assessment] | None = None) -> dict[str, tuple[Candidate, ...]]:
    """Every candidate per role, best first (roles without candidates are left out).

    ``state`` ranks odometry, pose and GPS topics together; the others are
    ``reference``, ``twist``, ``heading``, ``imu``, ``thrust`` (arrays in N,
    and PWM-like topics, which need a curve), ``disturbance``, ``current``,
    ``controller``.
    """
    chans = [(c.topic, c.msgtype, int(c.count)) for c in channels]
    of = lambda types: [c for c in chans if c[1] in types]  # noqa: E731
    isref = lambda c: bool(_words(c[0]) & set(_REF_WORDS))  # noqa: E731
    out: dict[str, list[Candidate]] = {}
    state = [_candidate("state", c, layout.ODOM_TOPIC, ("odom", "odometry", "vessel"), 10,
                        ["nav_msgs/Odometry: pose and twist (+10)"], assessed)
             for c in of(ODOM_TYPES) if not isref(c)]
    state += [_candidate("state", c, "", ("pose", "local", "position"), 0, ["a pose without twist"], assessed)
              for c in of(POSE_TYPES) if not isref(c)]
    state += [_candidate("state", c, "", ("fix", "gps", "gnss"), -5, ["GPS fixes: local plane, heading needed (-5)"])
              for c in of(GPS_TYPES)]
    out["state"] = state
    out["reference"] = [_candidate("reference", c, layout.REFERENCE_TOPIC, _REF_WORDS)
                        for c in of(ODOM_TYPES + POSE_TYPES) if isref(c)]
    out["twist"] = [_candidate("twist", c, "", ("velocity", "vel", "twist", "body"))
                    for c in of(TWIST_TYPES) if "current" not in _words(c[0])]
    out["heading"] = [_candidate("heading", c, "", _HEADING_WORDS) for c in of(HEADING_TYPES)
                      if _words(c[0]) & set(_HEADING_WORDS)]
    out["imu"] = [_candidate("imu", c, layout.IMU_TOPIC, ("imu", "data")) for c in of(("sensor_msgs/msg/Imu",))]
    out["thrust"] = [_candidate("thrust", c, layout.THRUST_TOPIC, _THRUST_WORDS) for c in of(ARRAY_TYPES)]
    out["thrust"] += [_candidate("thrust", c, "", _THRUST_WORDS, -10, ["PWM/actuator values: need a pwm curve "
                                                                       "or scale/offset (-10)"])
                      for c in of(PWM_TYPES)]
    out["disturbance"] = [_candidate("disturbance", c, layout.DISTURBANCE_TOPIC, ("disturbance", "wrench", "env"))
                          for c in of(("geometry_msgs/msg/WrenchStamped",))]
    out["current"] = [_candidate("current", c, layout.CURRENT_TOPIC, ("current",)) for c in of(TWIST_TYPES)
                      if "current" in _words(c[0])]
    out["controller"] = [_candidate("controller", c, layout.CONTROLLER_TOPIC, ())
                         for c in of(("diagnostic_msgs/msg/DiagnosticArray",))
                         if _words(c[0]) & {"controller", "control", "mpc"}]
    return {r: _ranked(cs) for r, cs in out.items() if cs}


def _state_role(c: Candidate) -> str:
    if c.msgtype in ODOM_TYPES:
        return "odom"
    return "gps" if c.msgtype in GPS_TYPES else "pose"


def guess_mapping(channels: Iterable[Any], base: TopicMapping | None = None,
                  assessed: Mapping[str, Assessment] | None = None) -> TopicMapping:
    """Guess roles from message types and topic names of ``channels`` (objects with topic, msgtype, count).

    Roles already in ``base`` (a mapping file or CLI flags) are kept. Each
    guess is marked ``guessed=True``; :meth:`TopicMapping.describe` lists them,
    and ``notes`` says what could not be guessed. ``assessed`` (topic ->
    :class:`Assessment`) brings in what the data says: geodetic positions get
    ``position = "geodetic"`` and rank below metric ones.
    """
    base = base or TopicMapping()
    channels = list(channels)
    ranking = rank_candidates(channels, assessed)
    roles = dict(base.roles)
    notes: list[str] = list(base.notes)
    used = set(base.topics())

    def best(role: str, exclude_pwm: bool = True) -> Candidate | None:
        for c in ranking.get(role, ()):
            if c.topic not in used and not (exclude_pwm and c.msgtype in PWM_TYPES):
                return c
        return None

    def put(role: str, c: Candidate | None, **kw: Any) -> None:
        if c is not None and role not in roles:
            kw = {"frame": base.frame, "time": base.time, **kw}
            roles[role] = RoleSpec(role, c.topic, msgtype=c.msgtype, guessed=True, **kw)
            used.add(c.topic)

    put("reference", best("reference"))
    if not any(r in roles for r in ("odom", "pose", "gps")):
        c = best("state")
        if c is not None:
            geo = bool(assessed and assessed.get(c.topic) and assessed[c.topic].geodetic)
            put(_state_role(c), c, **({"position": "geodetic"} if geo else {}))
    odom_twist_bad = "odom" in roles and bool(assessed and assessed.get(roles["odom"].topic)
                                              and assessed[roles["odom"].topic].twist)
    if ("odom" not in roles or odom_twist_bad) and "twist" not in roles:
        c = best("twist")
        if c is not None:
            put("twist", c, velocity_frame="world" if _words(c.topic) & _WORLD_WORDS else "body")
    if "gps" in roles and "heading" not in roles:
        put("heading", best("heading"), **({"frame": "ned"} if base.frame == "enu" else {}))  # compass: clockwise
    for role in ("imu", "thrust", "disturbance", "current", "controller"):
        put(role, best(role))
    if "thrust" not in roles:
        rc = [c.topic for c in ranking.get("thrust", ()) if c.msgtype in PWM_TYPES]
        if rc:
            notes.append(f"thrust: found {', '.join(rc)} but PWM/actuator values need a [thrust] table with a "
                         "pwm curve or scale/offset in a mapping file")
    if not any(r in roles for r in ("odom", "pose", "gps")):
        notes.append("state: no nav_msgs/Odometry, PoseStamped, PoseWithCovarianceStamped, Pose2D, NavSatFix or "
                     "Foxglove pose/location topic found; map the topic that holds the vessel's position as the "
                     "odom, pose or gps role")
    from fieldkit.io.mapping import ROLES

    ordered = {r: roles[r] for r in ROLES if r in roles}
    return replace(base, roles=ordered, notes=tuple(notes))
