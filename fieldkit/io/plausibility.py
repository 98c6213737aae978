"""Plausibility of a state source: is this really a boat's pose and velocity, in metres, radians, m/s?

A topic can decode perfectly and still mean something else than its type
says: an Odometry whose ``position`` holds latitude/longitude in degrees, a
twist that is all zeros while the pose moves, a yaw measured from north in an
ENU message, velocities in mm/s. Each check here returns the reason in words
(or ``None``), so the importer can turn it into a finding with the likely fix
and the guesser can rank candidates with it.

Checks work on plain arrays (metres, radians, seconds) and never raise on bad
data: a NaN-only input is "not enough data", not an error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fieldkit.recording.arrays import median, percentile

__all__ = ["Limits", "Track", "looks_geodetic", "pose_moves", "twist_unusable", "heading_offset", "implausible_motion",
           "windowed_velocity", "median_speed", "GEO_FRAME_WORDS"]

#: Frame ids that say "these are geographic coordinates".
GEO_FRAME_WORDS: tuple[str, ...] = ("wgs84", "wgs_84", "geo", "geodetic", "latlon", "lat_lon", "lla", "gps",
                                    "navsat", "earth_geo", "global")


@dataclass(frozen=True)
class Limits:
    """What a surface vessel does (generous: a fast RIB, not the paper's 0.2 m/s hull).

    Attributes:
        speed_mps: Sustained speed above this is a unit or frame error.
        yaw_rate_rps: Sustained yaw rate above this (e.g. deg/s read as rad/s).
        accel_mps2: Sustained horizontal acceleration above this.
        moving_mps: Speed over ground above which the boat counts as moving.
        window_s: Half-width of the displacement window used for speeds and courses
            (:meth:`Track.of` takes it).
    """

    speed_mps: float = 20.0
    yaw_rate_rps: float = 4.0
    accel_mps2: float = 5.0
    moving_mps: float = 0.1
    window_s: float = 1.0


def _finite(*arrays: np.ndarray) -> np.ndarray:
    ok = np.ones(len(arrays[0]), bool)
    for a in arrays:
        ok &= np.isfinite(np.asarray(a, float))
    return ok


def looks_geodetic(x: np.ndarray, y: np.ndarray, frame_id: str = "", t_s: np.ndarray | None = None,
                   limits: Limits = Limits()) -> str | None:
    """Why ``(x, y)`` look like (longitude, latitude) in degrees rather than metres, or ``None``.

    Degrees when every value lies within ±180/±90 and either the frame id says
    so, or the track is tiny compared with its distance from the origin — a
    metric track never moves micrometres while sitting tens of metres off its
    origin, a geodetic one does (0.2 m of boat motion is 2e-6 degrees) — and,
    read as degrees, it moves like a boat (with ``t_s``: a metric pose at rest
    whose noise would be hundreds of m/s as degrees stays metric). A pose that
    never changes cannot tell and stays metric.
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = _finite(x, y)
    if ok.sum() < 2:
        return None
    x, y = x[ok], y[ok]
    in_range = (np.all(np.abs(x) <= 180.0) and np.all(np.abs(y) <= 90.0)) or \
        (np.all(np.abs(x) <= 90.0) and np.all(np.abs(y) <= 180.0))
    if not in_range:
        return None
    words = set(frame_id.lower().replace("/", "_").replace("-", "_").split("_")) | {frame_id.lower().strip("/")}
    if words & set(GEO_FRAME_WORDS):
        return f"frame id {frame_id!r} names geographic coordinates"
    span = float(max(np.ptp(x), np.ptp(y)))
    centre = float(max(abs(median(x)), abs(median(y))))
    if span <= 0 or not _moves_like_a_boat_in_degrees(x, y, None if t_s is None else np.asarray(t_s, float)[ok],
                                                      limits):
        return None
    if centre >= 0.1 and span < 1e-3 and centre > 1e3 * span:
        return (f"values sit at ({median(x):.6f}, {median(y):.6f}) and move at most {span:.2g} "
                f"(as metres the boat would have moved {span * 1e3:.2g} mm in the whole run; as degrees that is "
                f"{span * 111e3:.3g} m)")
    if centre >= 1.0 and span < 0.05 and centre > 1e3 * span:
        return (f"values sit at ({median(x):.5f}, {median(y):.5f}) within ±{span:.2g}: "
                "latitude/longitude in degrees")
    return None


def _moves_like_a_boat_in_degrees(x: np.ndarray, y: np.ndarray, t: np.ndarray | None, limits: Limits) -> bool:
    """Read as degrees (either order), is the step-to-step speed a vessel's (90th percentile)?

    Three times the speed limit: GPS jitter between fixes is fast but not 100 m/s.
    """
    if t is None or len(t) < 3:
        return True
    dt = np.diff(t)
    good = dt > 0
    if not good.any():
        return True
    lat = y if np.all(np.abs(y) <= 90.0) else x
    scale = np.array([111_320.0 * max(np.cos(np.radians(float(median(lat)))), 1e-3), 111_320.0])
    speed = np.hypot(np.diff(x)[good] * scale[0], np.diff(y)[good] * scale[1]) / dt[good]
    return float(percentile(speed, 90)) <= 3 * limits.speed_mps


def _window(t: np.ndarray, window_s: float) -> tuple[np.ndarray, np.ndarray]:
    n = len(t)
    lo = np.clip(np.searchsorted(t, t - window_s, side="left"), 0, n - 1)
    hi = np.clip(np.searchsorted(t, t + window_s, side="right") - 1, 0, n - 1)
    return lo, hi


def _rate(t: np.ndarray, a: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    dt = t[hi] - t[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(dt > 0, (a[hi] - a[lo]) / dt, np.nan)


def windowed_velocity(t_s: np.ndarray, x: np.ndarray, y: np.ndarray,
                      window_s: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Inertial velocity (vx, vy) from the displacement over ±``window_s`` (robust to position noise)."""
    track = Track.of(t_s, x, y, window_s)
    return track.vx, track.vy


@dataclass(frozen=True)
class Track:
    """Positions over time with their windowed velocity, computed once for all the checks.

    Attributes:
        t, x, y: Times [s] (increasing) and internal-frame positions [m].
        vx, vy: Velocity from the displacement over ±``window_s`` [m/s] (NaN where undefined).
        lo, hi: Indices of each sample's window ends (for :meth:`rate`).
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def of(cls, t_s: np.ndarray, x: np.ndarray, y: np.ndarray, window_s: float = 1.0) -> Track:
        t, x, y = (np.asarray(a, float) for a in (t_s, x, y))
        n = len(t)
        if n < 3:
            nan, idx = np.full(n, np.nan), np.arange(n)
            return cls(t, x, y, nan, nan.copy(), idx, idx)
        lo, hi = _window(t, window_s)
        return cls(t, x, y, _rate(t, x, lo, hi), _rate(t, y, lo, hi), lo, hi)

    @property
    def speed(self) -> np.ndarray:
        """Speed over ground [m/s]."""
        return np.hypot(self.vx, self.vy)

    def rate(self, a: np.ndarray) -> np.ndarray:
        """Windowed time derivative of ``a`` (same window as the velocity)."""
        if len(self.t) < 3:
            return np.full(len(self.t), np.nan)
        return _rate(self.t, np.asarray(a, float), self.lo, self.hi)


def median_speed(track: Track) -> float:
    """Median speed over ground [m/s] (NaN without enough data)."""
    speed = track.speed
    speed = speed[np.isfinite(speed)]
    return float(median(speed)) if len(speed) else float("nan")


def pose_moves(track: Track, limits: Limits = Limits()) -> bool:
    """Whether the pose travels: at least 0.5 m of extent and moving speed for a tenth of the run."""
    ok = _finite(track.x, track.y)
    if ok.sum() < 3 or max(np.ptp(track.x[ok]), np.ptp(track.y[ok])) < 0.5:
        return False
    speed = track.speed
    speed = speed[np.isfinite(speed)]
    return bool(len(speed)) and bool(np.mean(speed > limits.moving_mps) >= 0.1)


def twist_unusable(u: np.ndarray, v: np.ndarray, r: np.ndarray, pose_speed: float | None = None) -> str | None:
    """Why a twist cannot be the boat's velocity (all NaN, all zero, constant), or ``None``.

    Call it only when the pose moves: a boat at rest has a zero twist. A
    constant twist counts only when it disagrees with ``pose_speed`` (the
    median speed over ground, when given): a simulated steady run may hold one.
    """
    cols = {"u": np.asarray(u, float), "v": np.asarray(v, float), "r": np.asarray(r, float)}
    n = len(cols["u"])
    if n == 0:
        return None
    finite = _finite(*cols.values())
    if finite.mean() < 0.5:
        return f"is NaN/Inf in {100 * (1 - finite.mean()):.0f} % of the messages"
    vals = {k: c[finite] for k, c in cols.items()}
    if all(np.all(c == 0) for c in vals.values()):
        return "is exactly zero in every message"
    if all(np.ptp(c) <= 1e-9 for c in vals.values()):
        speed = float(np.hypot(vals["u"][0], vals["v"][0]))
        if pose_speed is not None and abs(speed - pose_speed) <= max(0.05, 0.3 * pose_speed):
            return None
        return f"is constant (u, v, r = {vals['u'][0]:g}, {vals['v'][0]:g}, {vals['r'][0]:g}) in every message"
    return None


def heading_offset(track: Track, psi: np.ndarray, limits: Limits = Limits()) -> tuple[float, str] | None:
    """A heading that disagrees with the course over ground while moving: (offset [rad], why) or ``None``.

    The course is the direction of the displacement over ±``window_s``; the
    offset is the circular mean of course − heading over the moving samples.
    A consistent offset near ±90° or 180° is a convention mix-up (yaw measured
    from north in an ENU message, a sensor mounted rotated, a reversed body
    axis); course + heading being constant instead means the heading turns the
    other way round (a clockwise compass heading read as a counter-clockwise yaw).
    """
    psi = np.asarray(psi, float)
    vx, vy = track.vx, track.vy
    speed = track.speed
    moving = np.isfinite(speed) & (speed > limits.moving_mps) & np.isfinite(psi)
    if moving.sum() < 10 or moving.mean() < 0.1:
        return None
    course = np.arctan2(vy[moving], vx[moving])  # internal frame: x north, y east -> clockwise from north
    diff = np.exp(1j * (course - psi[moving]))
    mean = diff.mean()
    offset, consistency = float(np.angle(mean)), float(abs(mean))
    deg = np.degrees(offset)
    if consistency >= 0.8 and abs(deg) >= 60.0:
        snapped = int(90 * round(deg / 90.0)) or 180
        snapped = 180 if abs(snapped) == 180 else snapped
        if snapped == 180:
            why = ("the heading points opposite to the course over ground while moving: a body x axis "
                   "reversed (sensor mounted backwards) or the yaw of the wrong frame")
        else:
            side = "behind" if snapped > 0 else "ahead of"
            why = (f"the heading is {abs(snapped)}° {side} the course over ground while moving: the yaw looks "
                   "measured from north instead of east (a NED/compass heading in an ENU message) or the "
                   "sensor is mounted rotated by 90°")
        return offset, f"{why} (mean course − heading {deg:+.0f}°, consistency {consistency:.2f})"
    mirror = abs(np.exp(1j * (course + psi[moving])).mean())
    spread = float(np.ptp(np.unwrap(course)))
    if consistency < 0.8 and mirror >= 0.9 and spread > np.radians(45):
        return float("nan"), ("the heading turns the other way round than the course over ground: a clockwise "
                              "(NED/compass) heading read as a counter-clockwise ENU yaw, or the reverse")
    return None


def implausible_motion(track: Track, u: np.ndarray | None = None, r: np.ndarray | None = None,
                       limits: Limits = Limits()) -> list[str]:
    """Reasons why the motion is beyond a surface vessel's (sustained, 90th percentile), possibly none."""
    out: list[str] = []
    speed = track.speed
    speed = speed[np.isfinite(speed)]
    if len(speed) >= 5:
        p90 = float(percentile(speed, 90))
        if p90 > limits.speed_mps:
            out.append(f"speed over ground {p90:.3g} m/s (90th percentile) is beyond a surface vessel's "
                       f"{limits.speed_mps:g} m/s: positions in another unit (mm, cm) or frame")
        acc = np.hypot(track.rate(track.vx), track.rate(track.vy))
        acc = acc[np.isfinite(acc)]
        if len(acc) >= 5 and float(percentile(acc, 90)) > limits.accel_mps2 and p90 <= limits.speed_mps:
            out.append(f"acceleration {percentile(acc, 90):.3g} m/s² (90th percentile) is beyond a surface "
                       f"vessel's {limits.accel_mps2:g} m/s²: jumping positions or a wrong time base")
    for name, arr, lim, unit in (("surge u", u, limits.speed_mps, "m/s"), ("yaw rate r", r, limits.yaw_rate_rps,
                                                                          "rad/s")):
        if arr is None:
            continue
        a = np.abs(np.asarray(arr, float))
        a = a[np.isfinite(a)]
        if len(a) >= 5 and float(percentile(a, 90)) > lim:
            hint = "degrees read as radians?" if name.startswith("yaw") else "another unit or frame?"
            out.append(f"{name} {percentile(a, 90):.3g} {unit} (90th percentile) is beyond a surface vessel's "
                       f"{lim:g} {unit} ({hint})")
    return out
