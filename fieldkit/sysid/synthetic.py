"""Many excitation runs at once, for Monte Carlo studies of the identification.

:func:`simulate_excitation_batch` reproduces, run for run, what
``simulate(ExcitationController(duration, seed, params), get_scenario("excitation", scale),
duration_s=duration, seed=seed, params=params)`` returns (state, thrust and
disturbance tables; to ~1e-12, the only differences being numpy's and
math's last-bit rounding), but advances all runs together: one vectorised
RK4 step (the same casadi-generated code as :class:`VesselModel`, with one
parameter set per run) and one vectorised copy of
:class:`~fieldkit.sim.disturbances.DisturbanceProcess` that draws each run's
noise from its own seeded generator in the same order. 200 ten-minute runs
take well under a minute instead of a few minutes each.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from fieldkit.errors import SimulationError
from fieldkit.io.recording import STATE_COLUMNS, THRUST_COLUMNS, Recording
from fieldkit.model.params import VesselParams
from fieldkit.sim.disturbances import GRAVITY
from fieldkit.sim.excitation import excitation_signal
from fieldkit.sim.scenarios import Scenario, get_scenario

__all__ = ["simulate_excitation_batch", "BatchDisturbance"]


class BatchDisturbance:
    """:class:`~fieldkit.sim.disturbances.DisturbanceProcess` for ``len(seeds)`` runs at once."""

    def __init__(self, scenario: Scenario, seeds: Sequence[int]) -> None:
        self.waves, self.wind, self.current, self.scale = (scenario.waves, scenario.wind, scenario.current,
                                                           float(scenario.scale))
        self._rngs = [np.random.default_rng(int(s)) for s in seeds]
        n = len(seeds)
        self._wf = np.zeros((2, n))
        self._wn = np.zeros((2, n))
        self._drift = np.zeros((2, n))
        self._vc = np.full(n, self.scale * self.current.mean if self.current else 0.0)
        self._noise = np.empty((n, 0, 5))
        self._k = 0

    def _draw(self) -> np.ndarray:
        if self._k >= self._noise.shape[1]:
            self._noise = np.stack([rng.standard_normal((4096, 5)) for rng in self._rngs])
            self._k = 0
        row = self._noise[:, self._k]
        self._k += 1
        return row

    def current_inertial(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.current:
            return np.zeros_like(self._vc), np.zeros_like(self._vc)
        d = self.current.direction
        return self._vc * math.cos(d), self._vc * math.sin(d)

    def _wind(self, psi, u, v):
        w = self.wind
        rel = w.direction - psi
        u_rw = u - w.speed * np.cos(rel)
        v_rw = v - w.speed * np.sin(rel)
        vrw2 = u_rw * u_rw + v_rw * v_rw
        gamma = -np.arctan2(v_rw, u_rw)
        cdl = np.where(np.abs(gamma) <= math.pi / 2, w.cdl_bow, w.cdl_stern)
        cdl_lateral = cdl * w.area_frontal / w.area_lateral
        den = 1.0 - 0.5 * w.delta * (1.0 - cdl_lateral / w.cdt) * np.sin(2.0 * gamma) ** 2
        cx = -cdl * np.cos(gamma) / den
        cy = w.cdt * np.sin(gamma) / den
        cn = -0.18 * (gamma - np.copysign(math.pi / 2, gamma)) * cy
        q = 0.5 * w.rho_air * vrw2
        return q * cx * w.area_frontal, q * cy * w.area_lateral, q * cn * w.area_lateral * w.length

    def step(self, dt: float, psi, u, v):
        """Body-frame current ``(3, n)`` and force ``(3, n)`` to hold over this step; then advance."""
        s = self.scale
        n = psi.shape[0]
        X, Y, N = np.zeros(n), np.zeros(n), np.zeros(n)
        nu_c = np.zeros((3, n))
        if self.current:
            rel = self.current.direction - psi
            nu_c[0], nu_c[1] = self._vc * np.cos(rel), self._vc * np.sin(rel)
        if self.waves and s > 0:
            F, Nw = self._wf[1] + self._drift[0], self._wn[1] + self._drift[1]
            rel = self.waves.direction - psi
            X, Y, N = X + F * np.cos(rel), Y + F * np.sin(rel), N + Nw
        if self.wind and s > 0:
            fx, fy, fn = self._wind(psi, u, v)
            X, Y, N = X + s * fx, Y + s * fy, N + s * fn
        tau = np.stack([X, Y, N])
        self._advance(dt, psi, u, v)
        return nu_c, tau

    def _advance(self, dt, psi, u, v) -> None:
        s = self.scale
        xi = self._draw()
        sq = math.sqrt(dt)
        w = self.waves
        if w and s > 0:
            speed = np.hypot(u, v)
            heading_of_travel = psi + np.arctan2(v, u)  # atan2(0, 0) = 0 gives psi at rest, as the scalar code
            omega_e = np.abs(w.omega0 - w.omega0**2 / GRAVITY * speed * np.cos(w.direction - heading_of_travel))
            omega_e = np.maximum(omega_e, 1e-3)
            for state, sigma, k in ((self._wf, w.sigma, 0), (self._wn, w.sigma_yaw, 1)):
                x, xd = state[0].copy(), state[1].copy()
                xdd = -omega_e**2 * x - 2.0 * w.damping * omega_e * xd
                state[0] = x + dt * xd
                state[1] = xd + dt * xdd + s * w.gain * sigma * sq * xi[:, k]
            dmax = (s * w.drift_max, s * w.drift_max_yaw)
            for k in (0, 1):
                scale_k = 1.0 if k == 0 else w.drift_max_yaw / w.drift_max
                d = self._drift[k] + s * w.drift_sigma * scale_k * sq * xi[:, 2 + k]
                self._drift[k] = np.minimum(np.maximum(d, -dmax[k]), dmax[k])
        c = self.current
        if c:
            vc = self._vc + dt * (-c.mu * (self._vc - s * c.mean)) + s * c.sigma * sq * xi[:, 4]
            self._vc = np.minimum(np.maximum(vc, 0.0), s * c.v_max)


def simulate_excitation_batch(seeds: Sequence[int], *, scale: float = 0.3, duration_s: float = 600.0,
                              params: VesselParams | Sequence[VesselParams] | None = None,
                              scenario: Scenario | None = None, dt_plant: float = 0.01,
                              dt_control: float = 0.1) -> list[Recording]:
    """Excitation runs for every seed, as :func:`fieldkit.sim.simulate` would make them one by one.

    ``params`` is one parameter set for all runs or one per run (the truth of
    each run). Returns recordings with ``state``, ``thrust`` and ``disturbance``
    tables (no imu/reference/controller tables).
    """
    from fieldkit.model.codegen import to_python
    from fieldkit.model.dynamics import casadi_rk4

    seeds = [int(s) for s in seeds]
    R = len(seeds)
    if R == 0:
        return []
    scenario = scenario or get_scenario("excitation", scale)
    plist = list(params) if isinstance(params, Sequence) else [params or VesselParams()] * R
    if len(plist) != R:
        raise SimulationError(f"got {len(plist)} parameter sets for {R} seeds")
    substeps = int(round(dt_control / dt_plant))
    n = int(round(duration_s / dt_control))
    thrust = np.stack([excitation_signal(duration_s, dt_control, s, p)[1] for s, p in zip(seeds, plist)])
    fmax = np.array([p.f_max for p in plist])[:, None, None]
    thrust = np.clip(thrust, -fmax, fmax)
    p_cols = tuple(np.array([p.to_vector()[i] for p in plist]) for i in range(9))
    rk4 = to_python(casadi_rk4(), "numpy")
    dist = BatchDisturbance(scenario, seeds)
    x = np.tile(np.asarray(scenario.x0, float), (R, 1)).T.copy()  # (6, R)
    states, dist_rows = np.zeros((R, n, 6)), np.zeros((R, n, 5))
    h = (dt_plant,)
    for k in range(n):
        states[:, k] = x.T
        f = thrust[:, k].T
        acc = np.zeros((5, R))
        for _ in range(substeps):
            nu_c, tau = dist.step(dt_plant, x[2], x[3], x[4])
            x = np.array(rk4(x, f, p_cols, nu_c, tau, h)[0])
            acc[:3] += tau
            acc[3:] += dist.current_inertial()
        if not np.all(np.isfinite(x)):
            raise SimulationError(f"batched excitation simulation diverged at t={k * dt_control:.1f} s")
        dist_rows[:, k] = (acc / substeps).T
        x[2] = (x[2] + np.pi) % (2.0 * np.pi) - np.pi
    t_s = pd.Index(np.arange(n) * dt_control, name="t_s")
    out = []
    for j, (seed, p) in enumerate(zip(seeds, plist)):
        tables = {"state": pd.DataFrame(states[j], index=t_s, columns=list(STATE_COLUMNS)),
                  "thrust": pd.DataFrame(thrust[j], index=t_s, columns=list(THRUST_COLUMNS)),
                  "disturbance": pd.DataFrame(dist_rows[j], index=t_s, columns=["X", "Y", "N", "uc", "vc"])}
        meta = {"source": "simulation", "scenario": scenario.name, "scale": scenario.scale, "seed": seed,
                "controller": "excitation", "params": p.as_dict(), "dt_plant": dt_plant,
                "dt_control": dt_control, "t0_ns": 0}
        out.append(Recording(tables, meta))
    return out
