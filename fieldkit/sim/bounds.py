"""The disturbance bound w̄ of a scenario: the robust margin of the CBF filter (paper eq. 21).

The HOCBF's robust term needs a bound on the disturbance acceleration the
boat meets. It is derived here from the scenario's disturbance settings and
the vessel parameters, per unit of the non-dimensional scale (every force and
the current speed scale linearly, so w̄(s) = s·w̄(1)):

- waves: the force is the velocity of ẍ + 2λω ẋ + ω² x = K_w σ w, whose
  stationary standard deviation is σ_F = K_w σ / √(4 λ ω) (ω = ω₀); the bound
  is n_σ·σ_F (n_σ = 3: exceeded 0.3 % of the time) plus the drift clamp;
- wind: the largest force magnitude of the Blendermann model over all
  relative angles at the scenario's wind speed (boat at rest);
- current: at most V_c,max, acting through the damping, D ν_c, i.e. an
  acceleration ≤ V_c,max · max(d11/m11, d22/m22).

Translational: w̄ = (F_wave + F_wind) / min(m11, m22) + V_c,max · max(d11/m11, d22/m22)
(the force in the worst body direction, the lighter axis). Yaw:
w̄_r = (N_wave + N_wind) / m33. Neglected, each a few per cent here: the boat's
speed in the encounter frequency and the relative wind, and the Coriolis
coupling of the current, C(ν_r)ν_r − C(ν)ν, second order in the velocities.
For the paper scenario at scale 1: w̄ ≈ 0.21 m/s², w̄_r ≈ 0.08 rad/s².
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fieldkit.model.params import VesselParams
from fieldkit.sim.disturbances import wind_force
from fieldkit.sim.scenarios import Scenario

__all__ = ["DisturbanceBound", "disturbance_bound"]


@dataclass(frozen=True)
class DisturbanceBound:
    """Bounds of one scenario at its scale (forces [N], moments [N m], accelerations [m/s², rad/s²])."""

    wave_force: float
    wave_moment: float
    wind_force: float
    wind_moment: float
    current_speed: float
    w_bar: float
    w_bar_yaw: float


def disturbance_bound(scenario: Scenario, params: VesselParams | None = None, n_sigma: float = 3.0) -> DisturbanceBound:
    """w̄ and its parts for ``scenario`` at its scale (see the module docstring for the derivation)."""
    p = params or VesselParams()
    s = scenario.scale
    wave_f = wave_n = wind_f = wind_n = vc = 0.0
    w = scenario.waves
    if w is not None:
        std = w.gain / math.sqrt(4.0 * w.damping * w.omega0)
        wave_f = s * (n_sigma * std * w.sigma + w.drift_max)
        wave_n = s * (n_sigma * std * w.sigma_yaw + w.drift_max_yaw)
    if scenario.wind is not None:
        forces = np.array([wind_force(scenario.wind, psi, 0.0, 0.0) for psi in np.linspace(0, 2 * math.pi, 721)])
        wind_f = s * float(np.max(np.hypot(forces[:, 0], forces[:, 1])))
        wind_n = s * float(np.max(np.abs(forces[:, 2])))
    if scenario.current is not None:
        vc = s * scenario.current.v_max
    w_bar = (wave_f + wind_f) / min(p.m11, p.m22) + vc * max(p.d11 / p.m11, p.d22 / p.m22)
    w_bar_yaw = (wave_n + wind_n) / p.m33
    return DisturbanceBound(wave_f, wave_n, wind_f, wind_n, vc, w_bar, w_bar_yaw)
