"""Tube barriers around a reference path and their high-order CBF constraints, by casadi AD.

A path is the zero set of a residual h(x; θ): for the paper's sine
``h = y − A sin(ω x / v)`` (:class:`SinePathBarrier`, θ empty), for any
time-parameterised reference the signed cross-track error to the path near
the closest reference point (:class:`CrossTrackBarrier`, θ = that point, the
path heading and curvature, refreshed every step). The tube |h| ≤ c is kept
by the two barriers b₁ = c − h and b₂ = c + h (DESIGN §4: the paper prints
b₁ = h − c, b₂ = −h − c, which cannot both be ≥ 0).

:func:`build_hocbf` differentiates b along the one model definition
(``casadi_ode``, no disturbance) until the thrust appears: that order is the
relative degree m (2 for a position barrier, found by AD, not assumed). With
linear class-K functions α_i(s) = k_i s, ψ₀ = b, ψ_i = ψ̇_{i−1} + k_i ψ_{i−1},
the constraint (paper eqs. 20–21) is

    ψ̇_{m−1}(x, f) + k_m ψ_{m−1}(x) − ‖diag(w̄) ∂ψ_{m−1}/∂ν‖ ≥ 0,

affine in f: a(x) + G(x) f ≥ margin(x). The disturbance acts on the velocity
states ν = (u, v, r) as an acceleration bounded by w̄ = (w̄, w̄, w̄_r)
(ellipsoidal bound; for a position barrier ∂ψ₁/∂r ≡ 0 and the margin is
‖∂ψ₁/∂(u, v)‖·w̄, the paper's |∂ψ₁/∂x|·w̄ on the channels the disturbance
enters). Adding the two constraints cancels f: both can hold only while
margin ≤ k₁k₂c (for m = 2) — the robust tube's feasibility condition.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fieldkit.errors import ConfigError, ControllerError
from fieldkit.model.params import VesselParams

__all__ = ["SinePathBarrier", "CrossTrackBarrier", "build_hocbf", "barrier_for", "BARRIER_KINDS", "N_CBF_CONST"]

#: Constant input of the HOCBF function: c, w̄ (translational), w̄_r (yaw), gains k_1..k_4, vessel params (9).
N_CBF_CONST = 16
_MAX_ORDER = 4


@dataclass(frozen=True)
class SinePathBarrier:
    """h = y − A sin(ω x / v): the paper's path, for a reference with ``path_residual(ca, x, y)``."""

    reference: Any
    name: str = "sine-path"
    n_theta: int = 0

    def residual(self, ca: Any, x: Any, theta: Any) -> Any:
        return self.reference.path_residual(ca, x[0], x[1])

    def parameters(self, t: float, x: np.ndarray, ref: Any) -> np.ndarray:
        return np.zeros(0)


@dataclass(frozen=True)
class CrossTrackBarrier:
    """Signed cross-track error to the path of a time-parameterised reference (positive to the left).

    At each step the reference is searched for its closest point to the boat
    within ±``window_s`` of the current time; around it the path is
    approximated to second order (point p₀, heading θ, signed curvature κ):
    with d = p − p₀, h = n·d − ½κ (t·d)², t = (cos θ, sin θ), n = (−sin θ, cos θ).
    For a path along +x, h = y − y_path, the sign convention of the sine barrier.
    """

    window_s: float = 5.0
    resolution_s: float = 0.05
    curvature_max: float = 2.0
    name: str = "cross-track"
    n_theta: int = 4

    def residual(self, ca: Any, x: Any, theta: Any) -> Any:
        dx, dy = x[0] - theta[0], x[1] - theta[1]
        c, s = ca.cos(theta[2]), ca.sin(theta[2])
        along = c * dx + s * dy
        return -s * dx + c * dy - 0.5 * theta[3] * along**2

    def parameters(self, t: float, x: np.ndarray, ref: Any) -> np.ndarray:
        taus = t + np.arange(-self.window_s, self.window_s + 1e-9, self.resolution_s)
        taus = taus[taus >= 0.0] if np.any(taus >= 0.0) else taus
        pos = np.asarray(ref.state(taus), float)[:, :2]
        k = int(np.argmin((pos[:, 0] - x[0]) ** 2 + (pos[:, 1] - x[1]) ** 2))
        tau = float(taus[k])
        h = self.resolution_s
        vel = np.asarray(ref.velocity(np.array([tau - h, tau, tau + h])), float)
        speed = math.hypot(vel[1, 0], vel[1, 1])
        if speed > 1e-6:
            theta = math.atan2(vel[1, 1], vel[1, 0])
            acc = (vel[2] - vel[0]) / (2 * h)
            kappa = (vel[1, 0] * acc[1] - vel[1, 1] * acc[0]) / speed**3
        else:  # a reference at rest: its heading defines the line
            theta, kappa = float(np.asarray(ref.state(tau))[0, 2]), 0.0
        kappa = float(np.clip(kappa, -self.curvature_max, self.curvature_max))
        return np.array([pos[k, 0], pos[k, 1], theta, kappa])


#: The ``[cbf] barrier`` choices: ``auto`` takes the exact path function when the reference has one.
BARRIER_KINDS: tuple[str, ...] = ("auto", "sine-path", "cross-track")


def barrier_for(ref: Any, kind: str = "auto") -> SinePathBarrier | CrossTrackBarrier:
    """The tube barrier for a reference: ``kind`` of :data:`BARRIER_KINDS`.

    ``auto``: the exact path function when the reference has one (a sine),
    else the cross-track error. ``sine-path`` needs a reference with a path
    function (:class:`~fieldkit.sim.reference.SineReference`, or a logged one
    fitted by :func:`~fieldkit.sim.reference.fit_sine_path`).

    Raises:
        ConfigError: ``sine-path`` for a reference without a path function, or an unknown kind.
    """
    if kind not in BARRIER_KINDS:
        raise ConfigError(f"unknown barrier {kind!r}; choose one of: {', '.join(BARRIER_KINDS)}")
    if kind == "cross-track":
        return CrossTrackBarrier()
    if hasattr(ref, "path_residual"):
        return SinePathBarrier(ref)
    if kind == "sine-path":
        raise ConfigError("the sine-path barrier needs a reference whose path is a sine (y = A sin(k x + phi)); "
                          "this reference is not one: use barrier = \"cross-track\" (or \"auto\")")
    return CrossTrackBarrier()


def _depends_on(ca: Any, expr: Any, inputs: list[Any], var: Any, points: list[Any]) -> bool:
    """Whether ``expr`` depends on ``var``: structurally, and numerically at the sample points."""
    jac = ca.jacobian(expr, var)
    if jac.nnz() == 0:
        return False
    fn = ca.Function("dep", [*inputs, var], [jac])
    return any(float(np.max(np.abs(np.asarray(fn(*point))))) > 1e-12 for point in points)


def build_hocbf(barrier: Any, params: VesselParams, n_gains: int = 2) -> tuple[Any, int]:
    """``hocbf(x[6], theta, const[16]) -> (a[2], G[2x4], margin[2], b[2])`` and the relative degree.

    ``const`` = [c, w̄, w̄_r, k_1, k_2, k_3, k_4, vessel params (9)]. Raises
    :class:`ConfigError` when the relative degree exceeds the number of gains
    given and :class:`ControllerError` when the barrier never depends on the thrust.
    """
    import casadi as ca

    from fieldkit.model.dynamics import casadi_ode

    SX = ca.SX
    x, f, theta, cst = SX.sym("x", 6), SX.sym("f", 4), SX.sym("theta", barrier.n_theta), SX.sym("const", N_CBF_CONST)
    c, w_bar, w_bar_r, gains, p = cst[0], cst[1], cst[2], [cst[3 + i] for i in range(4)], cst[7:16]
    xdot = casadi_ode()(x, f, p, SX.zeros(3), SX.zeros(3))
    h = barrier.residual(ca, x, theta)
    rng = np.random.default_rng(0)
    pv = params.to_vector()
    points = [(np.concatenate([rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi, 1), rng.uniform(-0.5, 0.5, 3)]),
               np.concatenate([rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi, 1), rng.uniform(-0.5, 0.5, 1)])
               [: barrier.n_theta], rng.uniform(-6, 6, 4)) for _ in range(5)]
    typical = ca.vertcat(0.2, 0.2, 0.0, 2.0, 2.0, 2.0, 2.0, pv)
    a_rows, g_rows, margins, values = [], [], [], []
    degree = 0  # set by the first barrier, checked against by the second
    for b in (c - h, c + h):
        psi = b
        for order in range(1, _MAX_ORDER + 1):
            dpsi = ca.jacobian(psi, x) @ xdot
            if _depends_on(ca, ca.substitute(dpsi, cst, typical), [x, theta], f, points):
                if degree and degree != order:
                    raise ControllerError("the two tube barriers have different relative degrees")
                degree = order
                if order > n_gains:
                    raise ConfigError(f"barrier {barrier.name!r} has relative degree {order} but only "
                                      f"{n_gains} class-K gain(s) k are set")
                grad_nu = ca.jacobian(psi, x)[3:6]
                margin = ca.norm_2(ca.vertcat(w_bar * grad_nu[0], w_bar * grad_nu[1], w_bar_r * grad_nu[2]))
                g_rows.append(ca.jacobian(dpsi, f))
                a_rows.append(ca.substitute(dpsi, f, SX.zeros(4)) + gains[order - 1] * psi)
                margins.append(margin)
                values.append(b)
                break
            psi = dpsi + gains[order - 1] * psi
        else:
            raise ControllerError(f"barrier {barrier.name!r} does not depend on the thrust up to order "
                                  f"{_MAX_ORDER}: it cannot be enforced")
    fn = ca.Function("fk_hocbf_" + barrier.name.replace("-", "_"), [x, theta, cst],
                     [ca.densify(ca.vertcat(*a_rows)), ca.densify(ca.vertcat(*g_rows)),
                      ca.densify(ca.vertcat(*margins)), ca.densify(ca.vertcat(*values))],
                     ["x", "theta", "const"], ["a", "G", "margin", "b"])
    return fn, degree
