"""What an NMPC needs from a reference over its horizon, and plan bookkeeping.

The NMPC samples ``ref.state`` at ``t + k·dt``, k = 0..N. Headings are
continuous within a plan: the reference heading at each node is moved by
whole turns to lie within π of the predicted heading, so the cost on the
wrapped heading error stays smooth (no jump at ±π).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from fieldkit.errors import ControllerError

if TYPE_CHECKING:
    from fieldkit.model.params import VesselParams

__all__ = ["reference_window", "align_angles", "shift_plan", "FeedForward"]

_TWO_PI = 2.0 * math.pi


def reference_window(ref: Any, t: float, horizon: int, dt: float) -> np.ndarray:
    """The reference states at ``t + k·dt`` for k = 0..horizon, shape ``(horizon + 1, 6)``.

    A reference given as samples (``t_s`` attribute, e.g. a logged run) must
    span at least one horizon; past its end it is held at its last sample.
    """
    span = _span(ref)
    if span is not None and span[1] - span[0] < horizon * dt - 1e-9:
        raise ControllerError(
            f"reference {getattr(ref, 'name', type(ref).__name__)!r} covers {span[1] - span[0]:.2f} s but the "
            f"NMPC horizon needs {horizon * dt:.2f} s ({horizon} x {dt:g} s); use a longer reference or a "
            "shorter horizon")
    try:
        states = np.asarray(ref.state(t + dt * np.arange(horizon + 1)), dtype=float)
    except AttributeError as err:
        raise ControllerError(f"the reference must provide state(t) -> (n, 6) states: {err}") from None
    if states.shape != (horizon + 1, 6):
        raise ControllerError(f"reference.state returned shape {states.shape}, expected ({horizon + 1}, 6)")
    if not np.all(np.isfinite(states)):
        raise ControllerError(f"reference contains NaN or Inf between t = {t:.2f} s and t = "
                              f"{t + horizon * dt:.2f} s")
    return states


def _span(ref: Any) -> tuple[float, float] | None:
    t_s = getattr(ref, "t_s", None)
    if t_s is None:
        return None
    t_s = np.asarray(t_s, dtype=float)
    return (float(t_s[0]), float(t_s[-1])) if t_s.size else (0.0, 0.0)


def align_angles(angles: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``angles`` moved by whole turns to lie within π of ``target`` (element-wise)."""
    return angles + _TWO_PI * np.round((target - angles) / _TWO_PI)


def shift_plan(plan: np.ndarray) -> np.ndarray:
    """A plan of shape ``(n, m)`` advanced one step, its last row repeated."""
    out = np.empty_like(plan)
    out[:-1] = plan[1:]
    out[-1] = plan[-1]
    return out


class FeedForward:
    """Thrust that realises a reference motion: f = B_ν⁺ (ν̇_ref − a(x_ref)), clipped to ±f_max.

    With the model ν̇ = a(x) + B_ν f (the velocity rows of ``casadi_ode``,
    affine in f), ``a`` is the model at zero thrust (evaluated element-wise
    over the horizon by the model's NumPy translation) and ``B_ν`` its
    Jacobian in f (casadi AD, constant for this model). ν̇_ref is the
    finite difference of the reference's body velocities over the horizon.
    """

    def __init__(self, params: VesselParams, f_max: float, dt: float) -> None:
        import casadi as ca

        from fieldkit.compile.codegen import to_python
        from fieldkit.model.dynamics import casadi_ode

        ode = casadi_ode()
        self._ode = to_python(ode, "numpy")
        x, f = ca.SX.sym("x", 6), ca.SX.sym("f", 4)
        jac = ca.Function("jf", [x, f], [ca.jacobian(ode(x, f, params.to_vector(), ca.DM.zeros(3),
                                                             ca.DM.zeros(3)), f)])
        self._B_pinv = np.linalg.pinv(np.asarray(jac(np.zeros(6), np.zeros(4)))[3:6])
        self._p = params.to_vector().tolist()
        self._f_max, self._dt = f_max, dt

    def thrust(self, xref: np.ndarray) -> np.ndarray:
        """Feed-forward thrust at the first ``len(xref) - 1`` nodes, shape ``(n - 1, 4)``."""
        nu = xref[:, 3:6]
        nu_dot = np.gradient(nu, self._dt, axis=0)[:-1]
        cols = [xref[:-1, j] for j in range(6)]
        a = np.stack(np.broadcast_arrays(*self._ode(cols, [0.0] * 4, self._p, [0.0] * 3, [0.0] * 3)[0][3:6]),
                     axis=1)
        return np.clip((nu_dot - a) @ self._B_pinv.T, -self._f_max, self._f_max)
