"""The 3-DOF vessel model of DESIGN §3, defined once in casadi.

Everything else derives from :func:`casadi_ode`: the controllers' prediction
model and Jacobians (casadi AD), and the fast numeric plant step used by the
simulator and the identification (translated to Python by
:mod:`fieldkit.compile.codegen`).

State ``x = [x, y, psi, u, v, r]`` (internal frame), input ``f = [f1, f2, f3, f4]``,
parameter vector ``p`` in :data:`~fieldkit.model.params.PARAM_NAMES` order,
current ``nu_c`` in the body frame and environmental force ``tau_env`` in the
body frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from fieldkit.errors import ModelError
from fieldkit.model.params import VesselParams

__all__ = ["casadi_ode", "casadi_rk4", "casadi_plant_step", "python_model_functions", "thrust_matrix", "VesselModel", "N_STATE", "N_INPUT"]

N_STATE = 6
N_INPUT = 4


def _ode_expr(ca: Any, x: Any, f: Any, p: Any, nu_c: Any, tau: Any) -> Any:
    m11, m22, m33, d11, d22, d33, a_d, b_d = (p[i] for i in range(8))
    psi = x[2]
    u, v, r = x[3], x[4], x[5]
    ur, vr, rr = u - nu_c[0], v - nu_c[1], r - nu_c[2]
    # B f with B = [[1, 1, 0, 0], [0, 0, 1, 1], [a_d/2, -a_d/2, b_d/2, -b_d/2]]
    tx = f[0] + f[1] + tau[0]
    ty = f[2] + f[3] + tau[1]
    tn = a_d / 2 * (f[0] - f[1]) + b_d / 2 * (f[2] - f[3]) + tau[2]
    # C(nu_r) nu_r with C = [[0, 0, -m22 v], [0, 0, m11 u], [m22 v, -m11 u, 0]]
    cx = -m22 * vr * rr
    cy = m11 * ur * rr
    cn = m22 * vr * ur - m11 * ur * vr
    return ca.vertcat(
        ca.cos(psi) * u - ca.sin(psi) * v,
        ca.sin(psi) * u + ca.cos(psi) * v,
        r,
        (tx - cx - d11 * ur) / m11,
        (ty - cy - d22 * vr) / m22,
        (tn - cn - d33 * rr) / m33,
    )


@cache
def casadi_ode() -> Any:
    """``vessel_ode(x[6], f[4], p[9], nu_c[3], tau_env[3]) -> xdot[6]`` as a casadi SX function."""
    import casadi as ca

    x, f, p = ca.SX.sym("x", 6), ca.SX.sym("f", 4), ca.SX.sym("p", 9)
    nu_c, tau = ca.SX.sym("nu_c", 3), ca.SX.sym("tau_env", 3)
    return ca.Function("vessel_ode", [x, f, p, nu_c, tau], [_ode_expr(ca, x, f, p, nu_c, tau)],
                       ["x", "f", "p", "nu_c", "tau_env"], ["xdot"])


def _rk4_graph() -> tuple[list[Any], Any, Any]:
    """The inputs ``[x, f, p, nu_c, tau_env, h]``, RK4's next state and its first stage (the derivative)."""
    import casadi as ca

    ode = casadi_ode()
    x, f, p = ca.SX.sym("x", 6), ca.SX.sym("f", 4), ca.SX.sym("p", 9)
    nu_c, tau, h = ca.SX.sym("nu_c", 3), ca.SX.sym("tau_env", 3), ca.SX.sym("h")
    k1 = ode(x, f, p, nu_c, tau)
    k2 = ode(x + h / 2 * k1, f, p, nu_c, tau)
    k3 = ode(x + h / 2 * k2, f, p, nu_c, tau)
    k4 = ode(x + h * k3, f, p, nu_c, tau)
    return [x, f, p, nu_c, tau, h], x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), k1


@cache
def casadi_rk4() -> Any:
    """``vessel_rk4(x, f, p, nu_c, tau_env, h) -> x_next``: one RK4 step of length ``h``, inputs held."""
    import casadi as ca

    inputs, x_next, _ = _rk4_graph()
    return ca.Function("vessel_rk4", inputs, [x_next], ["x", "f", "p", "nu_c", "tau_env", "h"], ["x_next"])


@cache
def casadi_plant_step() -> Any:
    """``vessel_plant_step(x, f, p, nu_c, tau_env, h) -> (x_next, xdot)``: :func:`casadi_rk4`'s step and the
    derivative at its start (the simulated IMU's input; RK4's first stage, so it costs nothing more).

    The plant of :mod:`fieldkit.sim.interval` calls it from C once per run and plant step.
    """
    import casadi as ca

    inputs, x_next, xdot = _rk4_graph()
    return ca.Function("vessel_plant_step", inputs, [x_next, xdot], ["x", "f", "p", "nu_c", "tau_env", "h"],
                       ["x_next", "xdot"])


@cache
def python_model_functions(backend: str) -> tuple[Callable[..., Any], Callable[..., Any]]:
    """``(ode, rk4)`` of :func:`casadi_ode` / :func:`casadi_rk4` translated to Python (``"math"``: floats,
    ``"numpy"``: arrays), built once per process: the one translation of the model."""
    from fieldkit.compile.codegen import to_python

    return to_python(casadi_ode(), backend), to_python(casadi_rk4(), backend)


def thrust_matrix(params: VesselParams) -> np.ndarray:
    """The 3x4 allocation matrix B of DESIGN §3."""
    a, b = params.a_d / 2, params.b_d / 2
    return np.array([[1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.0], [a, -a, b, -b]])


_ZERO3 = (0.0, 0.0, 0.0)


def _floats(a: Any) -> Any:
    """Plain Python floats: numpy scalars make the generated scalar code several times slower."""
    return a.tolist() if isinstance(a, np.ndarray) else a


class VesselModel:
    """Numeric evaluation of the model for one parameter set.

    ``step`` works on one state (plain floats, no NumPy overhead); ``step_batch`` on arrays of
    shape ``(n, 6)`` (many boats or samples at once). Thrust is saturated to
    ``±f_max`` before it enters the model.
    """

    def __init__(self, params: VesselParams | None = None) -> None:
        self.params = params or VesselParams()
        self._p = tuple(self.params.to_vector().tolist())
        self._f_max = self.params.f_max
        self._ode_m, self._rk4_m = python_model_functions("math")
        self._ode_n, self._rk4_n = python_model_functions("numpy")

    def saturate(self, f: ArrayLike) -> np.ndarray:
        return np.clip(np.asarray(f, dtype=float), -self._f_max, self._f_max)

    def ode(self, x: ArrayLike, f: ArrayLike, nu_c: ArrayLike = _ZERO3, tau_env: ArrayLike = _ZERO3) -> np.ndarray:
        """State derivative (thrust saturated)."""
        f = self.saturate(f)
        return np.array(self._ode_m(x, f, self._p, nu_c, tau_env)[0])

    def step(self, x: ArrayLike, f: ArrayLike, h: float, nu_c: ArrayLike = _ZERO3,
             tau_env: ArrayLike = _ZERO3) -> np.ndarray:
        """One RK4 step of length ``h`` with thrust, current and forces held."""
        fm = self._f_max
        fs = [min(max(fi, -fm), fm) for fi in _floats(f)]
        out = self._rk4_m(_floats(x), fs, self._p, _floats(nu_c), _floats(tau_env), (h,))[0]
        if not math.isfinite(sum(out)):
            raise ModelError(f"vessel state became non-finite after a step from x={np.round(np.asarray(x, float), 4).tolist()}, "
                             f"f={fs}")
        return np.array(out)

    def step_batch(self, x: ArrayLike, f: ArrayLike, h: float, nu_c: ArrayLike | None = None,
                   tau_env: ArrayLike | None = None) -> np.ndarray:
        """RK4 step of ``n`` states at once: ``x`` (n, 6), ``f`` (n, 4), ``nu_c``/``tau_env`` (n, 3)."""
        x = np.asarray(x, float)
        n = x.shape[0]
        f = self.saturate(f)
        nu_c = np.zeros((n, 3)) if nu_c is None else np.asarray(nu_c, float)
        tau_env = np.zeros((n, 3)) if tau_env is None else np.asarray(tau_env, float)
        out = self._rk4_n(x.T, f.T, self._p, nu_c.T, tau_env.T, (h,))[0]
        return np.stack(np.broadcast_arrays(*out), axis=1)
