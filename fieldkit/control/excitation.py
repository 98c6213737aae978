"""Identification excitation: rich open-loop thrust on all four thrusters.

The signal is a sum, per generalised channel (surge force, sway force, yaw
moment), of random steps held 2–6 s, a linear chirp and a PRBS, allocated to
the thrusters through B, plus an independent PRBS on every thruster so each
thruster's gain is excited on its own. Holds long enough for the velocity to
settle (τ_surge = m11/d11 = 2 s, τ_sway = 3 s, τ_yaw = 1.1 s) make the
damping identifiable; the strong yaw channel makes m33 and d33 identifiable.
The run is open loop: the zero-mean signal keeps the speeds low.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fieldkit.control.base import HeldController
from fieldkit.model.dynamics import thrust_matrix
from fieldkit.model.params import VesselParams

__all__ = ["ExcitationSettings", "excitation_signal", "ExcitationController"]


@dataclass(frozen=True)
class ExcitationSettings:
    surge_n: float = 5.0
    sway_n: float = 5.0
    yaw_nm: float = 1.2
    hold_min_s: float = 2.0
    hold_max_s: float = 6.0
    chirp_f0_hz: float = 0.02
    chirp_f1_hz: float = 1.0
    prbs_n: float = 0.6
    prbs_period_s: float = 0.3


def _steps(rng: np.random.Generator, n: int, dt: float, amp: float, hold_min: float, hold_max: float) -> np.ndarray:
    out = np.empty(n)
    k = 0
    while k < n:
        hold = int(rng.uniform(hold_min, hold_max) / dt)
        out[k:k + hold] = rng.uniform(-amp, amp)
        k += hold
    return out


def _prbs(rng: np.random.Generator, n: int, dt: float, amp: float, period: float) -> np.ndarray:
    hold = max(1, int(round(period / dt)))
    bits = rng.integers(0, 2, size=n // hold + 1) * 2 - 1
    return amp * np.repeat(bits, hold)[:n]


def excitation_signal(duration_s: float, dt: float = 0.1, seed: int = 0,
                      params: VesselParams | None = None,
                      settings: ExcitationSettings | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Times and thrusts ``(t, f)`` with ``f`` of shape (n, 4), within ±f_max."""
    params = params or VesselParams()
    s = settings or ExcitationSettings()
    rng = np.random.default_rng(seed)
    n = int(round(duration_s / dt))
    t = np.arange(n) * dt
    tau = np.zeros((n, 3))
    amps = (s.surge_n, s.sway_n, s.yaw_nm)
    third = n // 3
    for j, amp in enumerate(amps):
        tau[:, j] = _steps(rng, n, dt, amp, s.hold_min_s, s.hold_max_s)
        # one chirp per channel, each in its own third of the run
        lo, hi = j * third, (j + 1) * third
        tc = t[lo:hi] - t[lo]
        span = max(tc[-1], dt) if tc.size else dt
        phase = 2 * np.pi * (s.chirp_f0_hz * tc + 0.5 * (s.chirp_f1_hz - s.chirp_f0_hz) / span * tc**2)
        tau[lo:hi, j] = 0.5 * tau[lo:hi, j] + 0.6 * amp * np.sin(phase)
    f = tau @ np.linalg.pinv(thrust_matrix(params)).T
    for i in range(4):
        f[:, i] += _prbs(rng, n, dt, s.prbs_n, s.prbs_period_s * (1 + 0.37 * i))
    peak = np.max(np.abs(f), axis=1, keepdims=True)
    f *= np.minimum(1.0, 0.95 * params.f_max / np.maximum(peak, 1e-12))
    return t, f


class ExcitationController(HeldController):
    """Plays :func:`excitation_signal` open loop (the ``excitation`` scenario's controller).

    Registered as ``"excitation"`` in :func:`fieldkit.control.registry.make_controller`.
    """

    def __init__(self, duration_s: float, seed: int = 0, params: VesselParams | None = None,
                 settings: ExcitationSettings | None = None, dt: float = 0.1) -> None:
        t, f = excitation_signal(duration_s, dt, seed, params, settings)
        super().__init__(t, f, name="excitation")
