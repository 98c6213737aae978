"""Reference trajectories: the paper's sine, waypoint paths and logged tables.

A reference is sampled at arbitrary times: ``state(t)`` returns the reference
state ``[x, y, psi, u, v, r]`` of shape ``(n, 6)`` and ``velocity(t)`` the
inertial velocity ``[xdot, ydot]`` of the reference point (used for feed-forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from fieldkit.errors import ConfigError
from fieldkit.model.frames import wrap_angle

__all__ = ["Reference", "SineReference", "WaypointReference", "TableReference", "SinePathTable", "fit_sine_path"]


@runtime_checkable
class Reference(Protocol):
    name: str

    def state(self, t: ArrayLike) -> np.ndarray: ...

    def velocity(self, t: ArrayLike) -> np.ndarray: ...


@dataclass(frozen=True)
class SineReference:
    """The paper's path: x_r = speed·t, y_r = amplitude·sin(omega·t).

    ``heading="paper"`` reproduces the authors' reference state (position only;
    psi_r = u_r = v_r = r_r = 0), ``"tangent"`` gives the consistent heading,
    body velocities and yaw rate of a boat pointing along the path.
    """

    speed: float = 0.2
    amplitude: float = 1.0
    omega: float = 0.2
    heading: str = "paper"
    name: str = "sine"

    def __post_init__(self) -> None:
        if self.heading not in ("paper", "tangent"):
            raise ConfigError(f"sine reference heading must be 'paper' or 'tangent', got {self.heading!r}")

    def velocity(self, t: ArrayLike) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        return np.stack([np.full_like(t, self.speed), self.amplitude * self.omega * np.cos(self.omega * t)], axis=1)

    def state(self, t: ArrayLike) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        out = np.zeros((t.size, 6))
        out[:, 0] = self.speed * t
        out[:, 1] = self.amplitude * np.sin(self.omega * t)
        if self.heading == "tangent":
            vel = self.velocity(t)
            ydd = -self.amplitude * self.omega**2 * np.sin(self.omega * t)
            out[:, 2] = np.arctan2(vel[:, 1], vel[:, 0])
            out[:, 3] = np.hypot(vel[:, 0], vel[:, 1])
            out[:, 5] = self.speed * ydd / (vel[:, 0] ** 2 + vel[:, 1] ** 2)
        return out

    def path_residual(self, ca: Any, x: Any, y: Any) -> Any:
        """h(x, y) = y - A sin(omega x / speed): zero on the path (casadi or numpy ``ca``)."""
        return y - self.amplitude * ca.sin(self.omega / self.speed * x)


@dataclass(frozen=True)
class WaypointReference:
    """Piecewise-linear path through waypoints travelled at constant speed, heading along each leg."""

    waypoints: tuple[tuple[float, float], ...] = ((0.0, 0.0), (10.0, 0.0), (10.0, 5.0), (20.0, 5.0))
    speed: float = 0.2
    name: str = "waypoints"

    def __post_init__(self) -> None:
        wp = np.asarray(self.waypoints, float)
        if wp.ndim != 2 or wp.shape[1] != 2 or len(wp) < 2:
            raise ConfigError("a waypoint reference needs at least two (x, y) waypoints")
        if self.speed <= 0:
            raise ConfigError(f"waypoint speed must be positive, got {self.speed}")
        if np.any(np.hypot(*np.diff(wp, axis=0).T) == 0):
            raise ConfigError("consecutive waypoints must differ")

    def _legs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        wp = np.asarray(self.waypoints, float)
        seg = np.diff(wp, axis=0)
        length = np.hypot(seg[:, 0], seg[:, 1])
        t_knots = np.concatenate([[0.0], np.cumsum(length) / self.speed])
        return wp, seg, length, t_knots

    def velocity(self, t: ArrayLike) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        wp, seg, length, t_knots = self._legs()
        leg = np.clip(np.searchsorted(t_knots, t, side="right") - 1, 0, len(seg) - 1)
        vel = seg[leg] / length[leg, None] * self.speed
        vel[t >= t_knots[-1]] = 0.0
        return vel

    def state(self, t: ArrayLike) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        wp, seg, length, t_knots = self._legs()
        tc = np.clip(t, 0.0, t_knots[-1])
        out = np.zeros((t.size, 6))
        out[:, 0] = np.interp(tc, t_knots, wp[:, 0])
        out[:, 1] = np.interp(tc, t_knots, wp[:, 1])
        leg = np.clip(np.searchsorted(t_knots, tc, side="right") - 1, 0, len(seg) - 1)
        out[:, 2] = np.arctan2(seg[leg, 1], seg[leg, 0])
        out[:, 3] = np.where(t < t_knots[-1], self.speed, 0.0)
        return out


@dataclass(frozen=True)
class TableReference:
    """A reference given as samples (e.g. the ``reference`` table of a logged run).

    Interpolated linearly between samples (the heading unwrapped first) and
    held before the first. Past the last sample it is held (``end="hold"``) or
    its position continues at the last sampled velocity (``end="continue"``:
    a log stops when the recording stops, not the mission, so a controller
    whose horizon looks past the end sees the path go on).
    """

    t_s: tuple[float, ...]
    states: tuple[tuple[float, ...], ...]
    name: str = "table"
    end: str = "hold"
    _arrays: tuple = field(init=False, repr=False, compare=False, default=())

    def __post_init__(self) -> None:
        ts = np.asarray(self.t_s, float)
        st = np.asarray(self.states, float).reshape(len(self.t_s), -1)
        cols = [np.unwrap(st[:, j]) if j == 2 else st[:, j].copy() for j in range(st.shape[1])]
        slopes = [np.gradient(st[:, k], ts) for k in (0, 1)] if ts.size >= 2 else []
        object.__setattr__(self, "_arrays", (ts, cols, slopes))

    @classmethod
    def from_arrays(cls, t_s: ArrayLike, states: ArrayLike, name: str = "table", end: str = "hold") -> TableReference:
        t_s = np.asarray(t_s, float)
        states = np.asarray(states, float)
        if states.ndim != 2 or states.shape != (t_s.size, 6) or t_s.size < 2:
            raise ConfigError("a table reference needs >= 2 samples of 6 states")
        if np.any(np.diff(t_s) <= 0):
            raise ConfigError("reference sample times must increase strictly")
        if end not in ("hold", "continue"):
            raise ConfigError(f"a table reference ends with 'hold' or 'continue', got {end!r}")
        return cls(tuple(t_s.tolist()), tuple(map(tuple, states.tolist())), name, end)

    def state(self, t: ArrayLike) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        ts, cols, slopes = self._arrays
        out = np.empty((t.size, 6))
        for j in range(6):
            out[:, j] = np.interp(t, ts, cols[j])
        if self.end == "continue" and ts.size >= 2:
            past = np.clip(t - ts[-1], 0.0, None)
            out[:, 0] += slopes[0][-1] * past
            out[:, 1] += slopes[1][-1] * past
        out[:, 2] = wrap_angle(out[:, 2])
        return out

    def velocity(self, t: ArrayLike) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        ts, _, slopes = self._arrays
        return np.stack([np.interp(t, ts, slopes[k]) for k in (0, 1)], axis=1)


@dataclass(frozen=True)
class SinePathTable:
    """A sampled reference whose path is a sine, y = A sin(k x + φ) + y₀, with that exact path function.

    Samples, interpolation and velocities are the table's; ``path_residual``
    gives a CBF filter the same barrier a filter following a
    :class:`SineReference` uses (the paper's h = y − sin x), so a replay of a
    logged sine run can run the filter that flew. Made by :func:`fit_sine_path`.
    """

    table: TableReference
    amplitude: float
    wavenumber: float
    phase: float = 0.0
    offset: float = 0.0
    name: str = "logged-sine"

    def _beyond(self, t: np.ndarray) -> tuple[np.ndarray, float, np.ndarray] | None:
        """Past the table's end (``end="continue"``): the mask, the x speed and x along the continued sine."""
        ts, cols, _ = self.table._arrays
        if self.table.end != "continue" or ts.size < 2 or not np.any(t > ts[-1]):
            return None
        past = t > ts[-1]
        vx = float((cols[0][-1] - cols[0][-2]) / (ts[-1] - ts[-2]))
        return past, vx, cols[0][-1] + vx * (t[past] - ts[-1])

    def state(self, t: ArrayLike) -> np.ndarray:
        """The table's samples; past the last one (``end="continue"``) the path goes on along the sine."""
        t = np.atleast_1d(np.asarray(t, float))
        out = self.table.state(t)
        beyond = self._beyond(t)
        if beyond is not None:
            past, _, x = beyond
            out[past, 0] = x
            out[past, 1] = self.amplitude * np.sin(self.wavenumber * x + self.phase) + self.offset
        return out

    def velocity(self, t: ArrayLike) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        out = self.table.velocity(t)
        beyond = self._beyond(t)
        if beyond is not None:
            past, vx, x = beyond
            out[past, 0] = vx
            out[past, 1] = self.amplitude * self.wavenumber * vx * np.cos(self.wavenumber * x + self.phase)
        return out

    def path_residual(self, ca: Any, x: Any, y: Any) -> Any:
        """h(x, y) = y − A sin(k x + φ) − y₀ (casadi or numpy ``ca``)."""
        return y - self.amplitude * ca.sin(self.wavenumber * x + self.phase) - self.offset


#: Largest RMS distance [m] of the samples from a fitted sine for the path to count as one.
SINE_FIT_TOL_M = 1e-3


def fit_sine_path(ref: TableReference, tol_m: float = SINE_FIT_TOL_M) -> SinePathTable | None:
    """The sine y = A sin(k x + φ) + y₀ through the reference's positions, or None when the path is not one.

    Least squares (``scipy.optimize.least_squares``) from a start read off the
    samples' zero crossings; the fit must pass within ``tol_m`` (RMS) of every
    sample and x must advance monotonically (a path that turns back is no graph
    y(x)).
    """
    from scipy.optimize import least_squares

    ts, cols, _ = ref._arrays
    x, y = np.asarray(cols[0], float), np.asarray(cols[1], float)
    if x.size < 8 or not (np.all(np.diff(x) > 0) or np.all(np.diff(x) < 0)):
        return None
    y0 = float(np.mean(y))
    amp = float(np.max(np.abs(y - y0)))
    if amp < 10 * tol_m:  # a straight line is no sine
        return None
    crossings = np.flatnonzero(np.diff(np.sign(y - y0)) != 0)
    span = abs(float(x[-1] - x[0]))
    k0 = math.pi * max(len(crossings), 1) / span
    best = None
    for k_start in (k0, 0.5 * k0, 2 * k0):
        for phase in (0.0, math.pi / 2, math.pi, -math.pi / 2):
            fit = least_squares(lambda p: p[0] * np.sin(p[1] * x + p[2]) + p[3] - y,
                                [amp, k_start, phase, y0], method="lm")
            if best is None or fit.cost < best.cost:
                best = fit
    assert best is not None
    a, k, phi, off = (float(v) for v in best.x)
    rms = math.sqrt(2 * best.cost / x.size)
    if not rms <= tol_m:
        return None
    if a < 0:
        a, phi = -a, phi + math.pi
    phi = float(wrap_angle(phi))
    return SinePathTable(ref, a, k, phi if abs(phi) > 1e-9 else 0.0, off if abs(off) > 1e-9 else 0.0)
