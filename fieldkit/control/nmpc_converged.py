"""The converged NMPC: the multiple-shooting NLP solved to tolerance by IPOPT (or fatrop).

The reference answer the RTI solver is measured against. Same model (the one
``casadi_rk4``), cost, bounds and heading handling as the RTI; the NLP uses
the exact Hessian and is warm-started from the shifted previous primal and
dual solution.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fieldkit.control.horizon import align_angles, shift_plan
from fieldkit.control.nmpc_settings import NMPCSettings
from fieldkit.model.params import VesselParams

__all__ = ["ConvergedSolver"]

NX, NU = 6, 4


class ConvergedSolver:
    """IPOPT/fatrop on the NMPC's NLP; variables interleaved ``[x_0, u_0, x_1, u_1, …, x_N]``."""

    compiled = False

    def __init__(self, params: VesselParams, settings: NMPCSettings, *, f_max: float) -> None:
        import casadi as ca

        from fieldkit.model.dynamics import casadi_rk4

        N = settings.horizon
        self.N, self.settings = N, settings
        rk4 = casadi_rk4()
        pv = ca.DM(params.to_vector())
        X = [ca.SX.sym(f"x{k}", NX) for k in range(N + 1)]
        U = [ca.SX.sym(f"u{k}", NU) for k in range(N)]
        x0, XR, UR = ca.SX.sym("x0", NX), ca.SX.sym("xref", NX, N + 1), ca.SX.sym("uref", NU, N)
        q, qN, r = (ca.DM(v) for v in (settings.q, settings.q_terminal, settings.r))
        cost: Any = 0
        g = [X[0] - x0]
        for k in range(N):
            ex, eu = X[k] - XR[:, k], U[k] - UR[:, k]
            cost += 0.5 * (ca.dot(q * ex, ex) + ca.dot(r * eu, eu))
            g.append(X[k + 1] - rk4(X[k], U[k], pv, ca.DM.zeros(3), ca.DM.zeros(3), settings.dt))
        ex = X[N] - XR[:, N]
        cost += 0.5 * ca.dot(qN * ex, ex)
        w = []
        for k in range(N):
            w += [X[k], U[k]]
        w.append(X[N])
        nlp: dict[str, Any] = {"x": ca.vertcat(*w), "p": ca.vertcat(x0, ca.vec(XR), ca.vec(UR)), "f": cost, "g": ca.vertcat(*g)}
        if settings.nlp_solver == "ipopt":
            opts: dict[str, Any] = {"ipopt": {"print_level": 0, "sb": "yes", "tol": settings.tol, "max_iter": settings.max_iter,
                              "warm_start_init_point": "yes", "warm_start_bound_push": 1e-9,
                              "warm_start_mult_bound_push": 1e-9, "mu_init": 1e-3},
                    "print_time": False, "expand": True}
        else:
            opts = {"structure_detection": "auto", "equality": [True] * (NX * (N + 1)), "expand": True,
                    "print_time": False,
                    "fatrop": {"print_level": 0, "tol": settings.tol, "max_iter": settings.max_iter}}
        self._solver = ca.nlpsol("nmpc", settings.nlp_solver, nlp, opts)
        nw = NX * (N + 1) + NU * N
        self._nw = nw
        lbw, ubw = np.full(nw, -np.inf), np.full(nw, np.inf)
        self._u_idx = np.concatenate([np.arange(k * (NX + NU) + NX, k * (NX + NU) + NX + NU) for k in range(N)])
        self._x_idx = np.concatenate([np.arange(k * (NX + NU), k * (NX + NU) + NX) for k in range(N + 1)])
        lbw[self._u_idx], ubw[self._u_idx] = -f_max, f_max
        self._lbw, self._ubw = lbw, ubw
        self._f_max = f_max
        self._u_ref = np.asarray(settings.u_ref)
        self.reset()

    def reset(self) -> None:
        self._w: np.ndarray | None = None
        self._lam_g: np.ndarray | None = None
        self._lam_x: np.ndarray | None = None

    def solve(self, x0: np.ndarray, xref: np.ndarray, uref: np.ndarray | None = None
              ) -> tuple[np.ndarray | None, np.ndarray | None, dict[str, Any]]:
        N = self.N
        if uref is None:
            uref = np.tile(self._u_ref, (N, 1))
        if self._w is None:
            w = np.zeros(self._nw)
            w[self._x_idx] = np.tile(x0, N + 1)
            w[self._u_idx] = np.tile(self._u_ref, N)
            lam_g, lam_x = np.zeros(NX * (N + 1)), np.zeros(self._nw)
        else:
            w = self._w
            lam_g = self._lam_g if self._lam_g is not None else np.zeros(NX * (N + 1))
            lam_x = self._lam_x if self._lam_x is not None else np.zeros(self._nw)
            Xg = w[self._x_idx].reshape(N + 1, NX)
            Xg[:, 2] = align_angles(Xg[:, 2], np.full(N + 1, x0[2]))
            w[self._x_idx] = Xg.ravel()
        Xg = w[self._x_idx].reshape(N + 1, NX)
        xr = xref.copy()
        xr[:, 2] = align_angles(xref[:, 2], Xg[:, 2])
        p = np.concatenate([x0, xr.ravel(), np.asarray(uref, float).ravel()])
        sol = self._solver(x0=w, p=p, lbx=self._lbw, ubx=self._ubw, lbg=0.0, ubg=0.0, lam_g0=lam_g, lam_x0=lam_x)
        stats = self._solver.stats()
        wopt = np.asarray(sol["x"]).ravel()
        info = {"qp_iter": int(stats.get("iter_count", -1)), "qp": self.settings.nlp_solver}
        if not stats.get("success", False) or not np.all(np.isfinite(wopt)):
            self.reset()
            return None, None, {**info, "ok": False, "reason": str(stats.get("return_status", "failed"))}
        X = wopt[self._x_idx].reshape(N + 1, NX)
        U = np.clip(wopt[self._u_idx].reshape(N, NU), -self._f_max, self._f_max)
        # shifted warm start of primal and dual
        self._w = self._shift(wopt)
        lam_g = np.asarray(sol["lam_g"]).ravel()
        self._lam_g = np.concatenate([lam_g[:NX], shift_plan(lam_g[NX:].reshape(N, NX)).ravel()])
        self._lam_x = self._shift(np.asarray(sol["lam_x"]).ravel())
        return U, X, {**info, "ok": True}

    def _shift(self, w: np.ndarray) -> np.ndarray:
        out = w.copy()
        out[self._x_idx] = shift_plan(w[self._x_idx].reshape(self.N + 1, NX)).ravel()
        out[self._u_idx] = shift_plan(w[self._u_idx].reshape(self.N, NU)).ravel()
        return out
