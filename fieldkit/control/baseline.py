"""A baseline tracking controller: computed-torque PD with feed-forward.

Runs exist before (and alongside) the MPC: the desired inertial acceleration
is the reference acceleration plus PD terms on the position/velocity error,
turned into a body force through the model (M ν̇ + C ν + D ν), allocated
through B and saturated.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from fieldkit.control.base import allocate, check_state
from fieldkit.model.frames import wrap_angle
from fieldkit.model.params import VesselParams

__all__ = ["BaselineSettings", "BaselineController"]


@dataclass(frozen=True)
class BaselineSettings:
    """PD gains (natural frequency ω [rad/s], damping ratio ζ) for position and heading."""

    omega_pos: float = 1.0
    zeta_pos: float = 1.0
    omega_yaw: float = 2.0
    zeta_yaw: float = 1.0


class BaselineController:
    name = "baseline"

    def __init__(self, params: VesselParams | None = None, settings: BaselineSettings | None = None) -> None:
        self.params = params or VesselParams()
        self.settings = settings or BaselineSettings()

    def reset(self) -> None:
        pass

    def step(self, t: float, x: np.ndarray, ref: Any) -> tuple[np.ndarray, dict[str, Any]]:
        start = time.perf_counter()
        x = check_state(x)
        p, s = self.params, self.settings
        r_state = ref.state(t)[0]
        vel = ref.velocity(t)[0]
        dt = 1e-3
        acc = (ref.velocity(t + dt)[0] - ref.velocity(max(t - dt, 0.0))[0]) / (t + dt - max(t - dt, 0.0))
        psi, u, v, r = x[2], x[3], x[4], x[5]
        c, sn = math.cos(psi), math.sin(psi)
        v_in = np.array([c * u - sn * v, sn * u + c * v])
        kp, kd = s.omega_pos**2, 2 * s.zeta_pos * s.omega_pos
        a_in = acc + kp * (r_state[:2] - x[:2]) + kd * (vel - v_in)
        # body acceleration: a_in = R (nu_dot + [-r v, r u])
        a_body = np.array([c * a_in[0] + sn * a_in[1], -sn * a_in[0] + c * a_in[1]]) - np.array([-r * v, r * u])
        kpy, kdy = s.omega_yaw**2, 2 * s.zeta_yaw * s.omega_yaw
        r_dot = kpy * float(wrap_angle(r_state[2] - psi)) + kdy * (r_state[5] - r)
        tau = np.array([
            p.m11 * a_body[0] - p.m22 * v * r + p.d11 * u,
            p.m22 * a_body[1] + p.m11 * u * r + p.d22 * v,
            p.m33 * r_dot + (p.m22 - p.m11) * u * v + p.d33 * r,
        ])
        f = allocate(tau, p)
        return f, {"status": "ok", "solve_ms": (time.perf_counter() - start) * 1e3}
