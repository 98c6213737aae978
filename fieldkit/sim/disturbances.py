"""Wave, wind and current disturbances (DESIGN §5, paper §IV-A).

Settings are frozen dataclasses; :class:`DisturbanceProcess` is the running,
seeded realisation of one scenario for one run. All processes are integrated
by Euler–Maruyama with the noise scaled by √dt, so their statistics do not
depend on the plant step. The non-dimensional ``scale`` multiplies every
force linearly (wave noise gain and drift bound, wind force) and the current
speed (mean, noise and clamp).

Conventions (internal frame, DESIGN §2): every direction angle is the
direction the disturbance *pushes towards*, measured like ψ (from x/north,
clockwise). ``beta = pi/2`` therefore pushes a boat heading north (ψ = 0)
to starboard (+Y). Forces are returned in the body frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple, TypeAlias

import numpy as np

from fieldkit.constants import GRAVITY
from fieldkit.errors import ConfigError

__all__ = ["WaveSettings", "WindSettings", "CurrentSettings", "DisturbanceProcess", "wind_force", "GRAVITY",
           "SCALE_QUANTUM", "realisation_seed", "PACKED_SETTINGS"]

#: Scales are told apart to this resolution when a realisation's seed is derived from them (a sweep refuses
#: two scales that agree to 6 significant digits, so distinct scales of one sweep never share a seed).
SCALE_QUANTUM = 1e-6


def realisation_seed(seed: int, scale: float) -> int:
    """The disturbance seed of the realisation ``(seed, scale)`` of a study: independent water per pair.

    ``numpy.random.SeedSequence`` of the entropy ``(seed, round(scale / SCALE_QUANTUM))`` gives the
    63-bit integer seed of one :class:`DisturbanceProcess` (a valid ``fieldkit simulate --seed``). Two
    scales, or two seeds, draw unrelated noise (not a scaled copy of one realisation); every controller
    run at one ``(seed, scale)`` meets the same water. The scale's value, not its index in a grid, enters,
    so the same (seed, scale) has the same water in any sweep that contains it.
    """
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ConfigError(f"a study seed must be an integer >= 0, got {seed!r}")
    if not math.isfinite(scale) or scale < 0:
        raise ConfigError(f"disturbance scale must be a finite number >= 0, got {scale}")
    state = np.random.SeedSequence([int(seed), int(round(scale / SCALE_QUANTUM))]).generate_state(1, np.uint64)
    return int(state[0]) >> 1

#: Rows of noise drawn at once per run (a block draw of ``(n, 5)`` gives the numbers of ``n`` draws of 5).
_BLOCK = 4096
#: The settings vector of :meth:`DisturbanceProcess.packed` (``flags``: 1 waves, 2 wind, 4 current; the last
#: two entries are derived constants, computed in Python as the numpy path computes them).
PACKED_SETTINGS: tuple[str, ...] = (
    "omega0", "damping", "gain", "sigma", "sigma_yaw", "drift_sigma", "drift_max", "drift_max_yaw", "wave_dir",
    "wind_speed", "wind_dir", "rho_air", "area_frontal", "area_lateral", "length", "cdl_bow", "cdl_stern", "cdt",
    "delta", "mu", "mean", "current_sigma", "v_max", "current_dir", "flags", "omega0_sq_over_g", "drift_yaw_ratio")

#: One value (a single run, floats) or one value per run (batch mode, numpy arrays).
FloatOrArray: TypeAlias = float | np.ndarray


@dataclass(frozen=True)
class WaveSettings:
    """Second-order wave filter (eqs. 25–29), force and yaw channels.

    ``K_w = 0.64`` is the paper's gain; ``sigma`` is the intensity of the
    driving white noise, tuned so that the default force has a standard
    deviation ≈ K_w·σ/√(4λω0) ≈ 0.34 N and peaks of about 1 N, as in the
    paper's study. The authors' ±5 N drift clamp is far above the paper's
    figure; we keep the drift small (±0.1 N) so that waves stay oscillatory.
    """

    omega0: float = 0.8
    damping: float = 0.1
    gain: float = 0.64
    sigma: float = 0.3
    sigma_yaw: float = 0.03
    drift_sigma: float = 0.01
    drift_max: float = 0.1
    drift_max_yaw: float = 0.01
    direction: float = math.pi / 2


@dataclass(frozen=True)
class WindSettings:
    """Constant wind with Blendermann-type coefficients (eq. 30)."""

    speed: float = 2.05
    direction: float = math.pi / 2
    rho_air: float = 1.225
    area_frontal: float = 0.045
    area_lateral: float = 0.09
    length: float = 0.9
    cdl_bow: float = 0.55
    cdl_stern: float = 0.6
    cdt: float = 0.9
    delta: float = 0.6


@dataclass(frozen=True)
class CurrentSettings:
    """Gauss–Markov current speed (eq. 31) with a fixed direction.

    V̇ = −μ (V − V̄) + σ w, clamped to [0, v_max]. The paper's process has no
    mean; without one a clamped zero-mean process sits at 0 half of the time,
    so we let it revert to V̄ = 0.1 m/s (half the clamp).
    """

    mu: float = 0.9
    mean: float = 0.1
    sigma: float = 0.08
    v_max: float = 0.2
    direction: float = math.pi / 2


class _Ops(NamedTuple):
    """The few functions the disturbance models need, for floats (math) or arrays (numpy)."""

    cos: Callable
    sin: Callable
    atan2: Callable
    hypot: Callable
    fabs: Callable
    copysign: Callable
    clip: Callable
    where: Callable


_SCALAR = _Ops(math.cos, math.sin, math.atan2, math.hypot, abs, math.copysign,
               lambda x, lo, hi: min(max(x, lo), hi), lambda c, a, b: a if c else b)
_ARRAY = _Ops(np.cos, np.sin, np.arctan2, np.hypot, np.abs, np.copysign, np.clip, np.where)


def wind_force(settings: WindSettings, psi: FloatOrArray, u: FloatOrArray, v: FloatOrArray,
               ops: _Ops = _SCALAR) -> tuple[FloatOrArray, FloatOrArray, FloatOrArray]:
    """Body-frame wind force and moment ``(X, Y, N)`` at heading ψ and body velocity (u, v).

    The relative wind angle γ = −atan2(v_rw, u_rw) is 0 for a head wind
    (wind from the bow) and +π/2 for a wind from port pushing to starboard.
    Works on floats, or on arrays with ``ops=_ARRAY``.
    """
    rel = settings.direction - psi
    u_rw = u - settings.speed * ops.cos(rel)
    v_rw = v - settings.speed * ops.sin(rel)
    vrw2 = u_rw * u_rw + v_rw * v_rw
    gamma = -ops.atan2(v_rw, u_rw)
    cdl = ops.where(ops.fabs(gamma) <= math.pi / 2, settings.cdl_bow, settings.cdl_stern)
    cdl_lateral = cdl * settings.area_frontal / settings.area_lateral
    den = 1.0 - 0.5 * settings.delta * (1.0 - cdl_lateral / settings.cdt) * ops.sin(2.0 * gamma) ** 2
    cx = -cdl * ops.cos(gamma) / den
    cy = settings.cdt * ops.sin(gamma) / den
    cn = -0.18 * (gamma - ops.copysign(math.pi / 2, gamma)) * cy
    q = 0.5 * settings.rho_air * vrw2
    return (q * cx * settings.area_frontal, q * cy * settings.area_lateral,
            q * cn * settings.area_lateral * settings.length)


class DisturbanceProcess:
    """A seeded realisation of waves + wind + current, for one run or many at once.

    With ``seed`` an integer the process works on floats (one run, a few µs a
    step); with a sequence of seeds it advances ``len(seed)`` independent runs
    together on numpy arrays, run ``j`` drawing exactly the noise a single
    process seeded ``seed[j]`` draws; ``scale`` may then be one value per run. Call :meth:`step` once per plant step
    with the current state (floats, or arrays of one entry per run); it
    returns the body-frame current velocity ``nu_c`` and environmental force
    ``tau_env`` (tuples of three) to hold over that step, then advances the
    processes by ``dt``.
    """

    def __init__(self, waves: WaveSettings | None, wind: WindSettings | None,
                 current: CurrentSettings | None, scale: float | Sequence[float] = 1.0,
                 seed: int | Sequence[int] = 0) -> None:
        if isinstance(seed, (int, np.integer)):
            self.batch = False
            seeds = [int(seed)]
        else:
            self.batch = True
            seeds = [int(s) for s in seed]
        scale_value: FloatOrArray
        if isinstance(scale, (int, float, np.integer, np.floating)):
            if not math.isfinite(scale) or scale < 0:
                raise ConfigError(f"disturbance scale must be a finite number >= 0, got {scale}")
            scale_value = float(scale)
            self._active = scale_value > 0
        else:  # one scale per run (batch mode)
            scales = np.asarray(scale, dtype=float)
            if not self.batch or scales.shape != (len(seeds),):
                raise ConfigError(f"one disturbance scale per run needs one seed per run; got {scales.size} scales "
                                  f"for {len(seeds)} seed(s)")
            if not np.all(np.isfinite(scales)) or np.any(scales < 0):
                raise ConfigError(f"disturbance scales must be finite numbers >= 0, got {scales.tolist()}")
            self._active = bool(np.any(scales > 0))  # runs at scale 0 compute exact zeros
            scale_value = scales
        self.waves, self.wind, self.current = waves, wind, current
        self.scale: FloatOrArray = scale_value
        self._rngs = [np.random.default_rng(s) for s in seeds]
        self._ops = _ARRAY if self.batch else _SCALAR
        zero: FloatOrArray = np.zeros(len(seeds)) if self.batch else 0.0
        self._zero = zero
        # wave filter states [x, xdot] for force and yaw, drifts, current speed
        self._wf: list[FloatOrArray] = [zero, zero]
        self._wn: list[FloatOrArray] = [zero, zero]
        self._drift: list[FloatOrArray] = [zero, zero]
        self._vc: FloatOrArray = zero + (self.scale * current.mean if current else 0.0)
        self._noise = np.empty((0, 5))
        self._k = 0

    def _refill(self) -> None:
        """The next 4096 plant steps' noise of every run (one block draw: the same numbers as 4096 draws of 5)."""
        blocks = [rng.standard_normal((_BLOCK, 5)) for rng in self._rngs]
        self._noise = np.stack(blocks, axis=-1) if self.batch else blocks[0]
        self._k = 0

    def _draw(self) -> np.ndarray:
        """Five standard normals (one row; per run in batch mode: shape (5, n))."""
        if self._k >= len(self._noise):
            self._refill()
        row = self._noise[self._k]
        self._k += 1
        return row

    def take_noise(self, n: int) -> np.ndarray:
        """The noise of the next ``n`` plant steps, shape ``(runs, n, 5)``: what ``n`` calls of :meth:`step`
        would draw, in the same order (for the compiled plant of :mod:`fieldkit.sim.interval`)."""
        out = np.empty((len(self._rngs), n, 5))
        got = 0
        while got < n:
            if self._k >= len(self._noise):
                self._refill()
            m = min(n - got, len(self._noise) - self._k)
            chunk = self._noise[self._k:self._k + m]
            out[:, got:got + m] = chunk.transpose(2, 0, 1) if self.batch else chunk[None]
            self._k += m
            got += m
        return out

    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """``(settings, state)`` for the compiled plant: the settings vector of :data:`PACKED_SETTINGS` and the
        state ``(runs, 8)``: wave filter ``x, xdot`` of force and yaw, the two drifts, current speed, scale."""
        w, wd, c = self.waves, self.wind, self.current
        R = len(self._rngs)
        cfg = np.zeros(len(PACKED_SETTINGS))
        if w:
            cfg[0:9] = (w.omega0, w.damping, w.gain, w.sigma, w.sigma_yaw, w.drift_sigma, w.drift_max,
                        w.drift_max_yaw, w.direction)
            cfg[25], cfg[26] = w.omega0**2 / GRAVITY, w.drift_max_yaw / w.drift_max
        if wd:
            cfg[9:19] = (wd.speed, wd.direction, wd.rho_air, wd.area_frontal, wd.area_lateral, wd.length,
                         wd.cdl_bow, wd.cdl_stern, wd.cdt, wd.delta)
        if c:
            cfg[19:24] = (c.mu, c.mean, c.sigma, c.v_max, c.direction)
        cfg[24] = (1.0 if w and self._active else 0.0) + (2.0 if wd and self._active else 0.0) + (4.0 if c else 0.0)
        state = np.zeros((R, 8))
        for i, value in enumerate((*self._wf, *self._wn, *self._drift, self._vc, self.scale)):
            state[:, i] = value
        return cfg, state

    def unpack(self, state: np.ndarray) -> None:
        """Take the state ``(runs, 8)`` of :meth:`packed` back, after the compiled plant advanced it."""
        cols: list[FloatOrArray] = ([state[:, i].copy() for i in range(7)] if self.batch
                                    else [float(v) for v in state[0, :7]])
        self._wf, self._wn, self._drift = cols[0:2], cols[2:4], cols[4:6]
        self._vc = cols[6]

    def wave_force_magnitude(self) -> tuple[FloatOrArray, FloatOrArray]:
        """Current wave force F and moment N (before projection on the body axes)."""
        return self._wf[1] + self._drift[0], self._wn[1] + self._drift[1]

    def current_inertial(self) -> tuple[FloatOrArray, FloatOrArray]:
        """Current velocity in the inertial frame (x, y)."""
        if not self.current:
            return self._zero, self._zero
        return self._vc * math.cos(self.current.direction), self._vc * math.sin(self.current.direction)

    def step(self, dt: float, psi: FloatOrArray, u: FloatOrArray, v: FloatOrArray
             ) -> tuple[tuple[FloatOrArray, FloatOrArray, FloatOrArray], tuple[FloatOrArray, FloatOrArray, FloatOrArray]]:
        s, ops, zero = self.scale, self._ops, self._zero
        X = Y = N = zero
        nu_c = (zero, zero, zero)
        c = self.current
        if c:
            rel = c.direction - psi
            nu_c = (self._vc * ops.cos(rel), self._vc * ops.sin(rel), zero)
        w = self.waves
        if w and self._active:
            F, Nw = self.wave_force_magnitude()
            rel = w.direction - psi
            X = X + F * ops.cos(rel)
            Y = Y + F * ops.sin(rel)
            N = N + Nw
        wd = self.wind
        if wd and self._active:
            fx, fy, fn = wind_force(wd, psi, u, v, ops)
            X = X + s * fx
            Y = Y + s * fy
            N = N + s * fn
        tau = (X, Y, N)
        self._advance(dt, psi, u, v)
        return nu_c, tau

    def _advance(self, dt: float, psi: FloatOrArray, u: FloatOrArray, v: FloatOrArray) -> None:
        s, ops = self.scale, self._ops
        xi = self._draw()
        sq = math.sqrt(dt)
        w = self.waves
        if w and self._active:
            speed = ops.hypot(u, v)
            heading_of_travel = psi + ops.atan2(v, u)  # atan2(0, 0) = 0: at rest, the heading
            omega_e = ops.fabs(w.omega0 - w.omega0**2 / GRAVITY * speed * ops.cos(w.direction - heading_of_travel))
            omega_e = ops.clip(omega_e, 1e-3, math.inf)
            for state, sigma, k in ((self._wf, w.sigma, 0), (self._wn, w.sigma_yaw, 1)):
                x, xd = state
                xdd = -omega_e**2 * x - 2.0 * w.damping * omega_e * xd
                state[0] = x + dt * xd
                state[1] = xd + dt * xdd + s * w.gain * sigma * sq * xi[k]
            dmax = (s * w.drift_max, s * w.drift_max_yaw)
            for k in (0, 1):
                scale_k = 1.0 if k == 0 else w.drift_max_yaw / w.drift_max
                d = self._drift[k] + s * w.drift_sigma * scale_k * sq * xi[2 + k]
                self._drift[k] = ops.clip(d, -dmax[k], dmax[k])
        c = self.current
        if c:
            vc = self._vc + dt * (-c.mu * (self._vc - s * c.mean)) + s * c.sigma * sq * xi[4]
            self._vc = ops.clip(vc, 0.0, s * c.v_max)
