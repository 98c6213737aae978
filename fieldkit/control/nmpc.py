"""The paper's NMPC tracking controller (DESIGN §4, eqs. 15–19) behind the one step interface.

Multiple shooting, RK4 over the model of DESIGN §3 (``casadi_rk4``, the one
definition), horizon N_c = 40 × 0.1 s, cost
½Σ(‖x_k − x_ref,k‖²_Wq + ‖u_k − u_ref‖²_Wu) + ½‖x_N − x_ref,N‖²_WN,
|f_i| ≤ 6 N, heading error wrapped. Two solvers behind the same controller:

- ``rti`` (default): one Gauss-Newton QP per step, solved exactly by a
  Riccati-based active-set method in compiled C (:mod:`.nmpc_rti`);
- ``converged``: IPOPT (or fatrop) to tolerance (:mod:`.nmpc_converged`).

The reference is sampled at ``t + k·0.1`` s. With the paper's sine reference
(``heading="paper"``) the reference heading, surge, sway and yaw rate are
all zero — the authors' code — so Wq's 10s on ψ, u, v, r pull the boat
towards standing still, pointing north: the boat lags the reference point
(a calm-water MAE several times that of ``heading="tangent"``). fieldkit keeps the paper's choice as the default for
reproduction; ``SineReference(heading="tangent")`` gives the consistent one.

A failed solve never returns NaN thrust: the controller applies the next
entry of its previous plan (shifted), counts the step in ``failures`` and
reports ``status = "fallback: <reason>"``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from fieldkit.control.base import check_state
from fieldkit.control.horizon import reference_window
from fieldkit.control.nmpc_settings import NMPCSettings
from fieldkit.model.params import VesselParams

__all__ = ["NMPCController"]


class NMPCController:
    """NMPC with the ``rti`` or ``converged`` solver (``settings.solver``).

    Args:
        params: Vessel parameters of the prediction model (default: the paper's).
        settings: Weights, horizon and solver (default: the paper's, RTI).
        name: Controller name in recordings (default ``"mpc"``).
        f_max: The thrust bound [N], resolved by the registry (default:
            ``settings.thrust_bound(params.f_max)``); a CBF filter around this
            controller takes the same bound.
        cache_dir: Where the compiled RTI solver is cached (default: see
            :func:`fieldkit.compile.codecache.cache_dir`).

    ``info`` of a step: ``status`` ("ok" or "fallback: ..."), ``solve_ms``,
    ``solver``, ``qp_iter`` (active-set or NLP iterations), ``failures``
    (so far in this run). ``plan`` holds the last predicted states and thrusts.
    """

    def __init__(self, params: VesselParams | None = None, settings: NMPCSettings | None = None,
                 name: str = "mpc", cache_dir: Path | None = None, f_max: float | None = None) -> None:
        self.params = params or VesselParams()
        self.settings = settings or NMPCSettings()
        self.name = name
        self.f_max = self.settings.thrust_bound(self.params.f_max) if f_max is None else float(f_max)
        if self.settings.solver == "rti":
            from fieldkit.control.nmpc_rti import RTISolver

            self._solver: Any = RTISolver(self.params, self.settings, cache_dir, f_max=self.f_max)
        else:
            from fieldkit.control.nmpc_converged import ConvergedSolver

            self._solver = ConvergedSolver(self.params, self.settings, f_max=self.f_max)
        self.compiled = self._solver.compiled
        self._feedforward = None
        if self.settings.feedforward:
            from fieldkit.control.horizon import FeedForward

            self._feedforward = FeedForward(self.params, self.f_max, self.settings.dt)
        self.reset()

    def reset(self) -> None:
        """Forget the warm start and the counters (call between runs)."""
        self._solver.reset()
        self.failures = 0
        self.steps = 0
        self._plan_u: np.ndarray | None = None
        self._plan_x: np.ndarray | None = None
        self._plan_age = 0

    @property
    def plan(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The last successful plan: predicted states (N+1, 6) and thrusts (N, 4)."""
        return self._plan_x, self._plan_u

    def step(self, t: float, x: ArrayLike, ref: Any) -> tuple[np.ndarray, dict[str, Any]]:
        start = time.perf_counter()
        x = check_state(x)
        s = self.settings
        xref = reference_window(ref, float(t), s.horizon, s.dt)
        self.steps += 1
        uref = self._feedforward.thrust(xref) if self._feedforward is not None else None
        U, X, info = self._solver.solve(x, xref, uref)
        if info["ok"]:
            f = U[0].copy()
            self._plan_u, self._plan_x, self._plan_age = U.copy(), X.copy(), 0
            status = "ok"
        else:
            self.failures += 1
            f = self._fallback_thrust()
            status = f"fallback: {info['reason']}"
        return f, {"status": status, "solve_ms": (time.perf_counter() - start) * 1e3, "solver": s.solver,
                   "qp_iter": info["qp_iter"], "qp": info["qp"], "failures": self.failures}

    def _fallback_thrust(self) -> np.ndarray:
        """The next thrust of the last good plan, or the input reference when there is none left."""
        self._plan_age += 1
        if self._plan_u is None or self._plan_age >= len(self._plan_u):
            return np.asarray(self.settings.u_ref, dtype=float).copy()
        return self._plan_u[self._plan_age].copy()
