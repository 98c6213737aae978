"""Real-time-iteration NMPC: one Gauss-Newton QP per step, solved by a Riccati recursion.

The QP of one RTI step (multiple shooting, linearised at the shifted previous
plan x̄, ū) is an LQ problem with affine dynamics and box bounds on the thrust::

    min Σ ½‖x_k − x_ref,k‖²_Wq + ½‖u_k − u_ref‖²_Wu + ½‖x_N − x_ref,N‖²_WN
    s.t. x_0 = x̂,  x_{k+1} = A_k x_k + B_k u_k + c_k,  −f_max ≤ u_k ≤ f_max

with A_k, B_k the casadi Jacobians of the one RK4 model (``casadi_rk4``) and
c_k = F(x̄_k, ū_k) − A_k x̄_k − B_k ū_k (the multiple-shooting gaps). The
Gauss-Newton Hessian is the (constant, positive definite) weight matrix, so
the QP is strictly convex.

It is solved exactly by a primal-dual active-set method on the thrust bounds
(Hintermüller–Ito–Kunisch): each iteration fixes the currently active bounds
and solves the equality-constrained LQ problem by one backward Riccati sweep
and one forward sweep (O(N), a casadi ``mapaccum`` compiled to C), which also
returns the bound multipliers; the active set is updated from them until it
repeats (usually at once: the previous, shifted active set is the dual warm
start). If it does not settle in ``active_set_iter`` iterations, the same QP
goes to OSQP in sparse form, whose status is checked.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Any

import numpy as np

from fieldkit.compile.codecache import numeric_function
from fieldkit.control.horizon import align_angles
from fieldkit.control.nmpc_settings import NMPCSettings
from fieldkit.model.params import VesselParams

__all__ = ["build_rti_function", "RTISolver", "SparseLQ", "rti_library_source"]

NX, NU, NP = 6, 4, 9
#: Layout of the constant input: vessel params, q, q_terminal, r, lower and upper thrust bound.
_CONST = {"p": (0, 9), "q": (9, 15), "qN": (15, 21), "r": (21, 25), "lb": (25, 29), "ub": (29, 33)}
N_CONST = 33
_TWO_PI = 2.0 * math.pi
_TOL = 1e-9  # [N] slack of the bound tests of the active-set loop


def _chol_solve(ca: Any, H: Any, R: Any) -> Any:
    """Solve H X = R for a small symmetric positive definite SX matrix H by an unrolled Cholesky."""
    n, m = H.shape[0], R.shape[1]
    L: list[list[Any]] = [[None] * n for _ in range(n)]
    for j in range(n):
        L[j][j] = ca.sqrt(H[j, j] - sum(L[j][k] ** 2 for k in range(j)))
        for i in range(j + 1, n):
            L[i][j] = (H[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    cols = []
    for c in range(m):
        y: list[Any] = [None] * n
        for i in range(n):
            y[i] = (R[i, c] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i]
        x: list[Any] = [None] * n
        for i in reversed(range(n)):
            x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))) / L[i][i]
        cols.append(ca.vertcat(*x))
    return ca.horzcat(*cols)


def _stage_functions(ca: Any, dt: float) -> tuple[Any, Any]:
    """Backward (linearise + Riccati) and forward (rollout + multipliers) stage functions."""
    from fieldkit.model.dynamics import casadi_rk4

    SX = ca.SX
    cst = SX.sym("cst", N_CONST)
    p, q, r = cst[0:9], cst[9:15], cst[21:25]
    lb, ub = cst[25:29], cst[29:33]
    P_vec, s = SX.sym("P", NX * NX), SX.sym("s", NX)
    xb, ubar = SX.sym("xb", NX), SX.sym("ubar", NU)
    xr, ur = SX.sym("xr", NX), SX.sym("ur", NU)
    mlo, mhi = SX.sym("mlo", NU), SX.sym("mhi", NU)
    x_next = casadi_rk4()(xb, ubar, p, SX.zeros(3), SX.zeros(3), dt)
    A = ca.jacobian(x_next, xb)
    B = ca.jacobian(x_next, ubar)
    c = x_next - A @ xb - B @ ubar
    P = ca.reshape(P_vec, NX, NX)
    PA, PB, sp = P @ A, P @ B, P @ c + s
    Quu = ca.diag(r) + B.T @ PB
    Qux = B.T @ PA
    Qxx = ca.diag(q) + A.T @ PA
    qu = -r * ur + B.T @ sp
    qx = -q * xr + A.T @ sp
    # bounds fixed by the active set: u_i = bound_i; the free block is solved, the fixed one is identity
    fixed = mlo + mhi
    free = 1 - fixed
    bound = mlo * lb + mhi * ub
    H = ca.diag(free) @ Quu @ ca.diag(free) + ca.diag(fixed)
    sol = _chol_solve(ca, H, ca.horzcat(ca.diag(free) @ Qux, free * (qu + Quu @ (fixed * bound))))
    K = -sol[:, :NX]
    k = -sol[:, NX] + fixed * bound
    # value function of the policy u = K x + k (the fixed rows of K vanish, the free ones are stationary)
    P_new = Qxx + Qux.T @ K
    P_new = 0.5 * (P_new + P_new.T)
    s_new = qx + Qux.T @ k
    backward = ca.Function("rti_backward", [P_vec, s, xb, ubar, cst, xr, ur, mlo, mhi],
                           [ca.vec(P_new), s_new, ca.vec(K), k, ca.vec(A), ca.vec(B), c])
    xk, K_vec, kk = SX.sym("x", NX), SX.sym("K", NU * NX), SX.sym("k", NU)
    A_vec, B_vec, ck = SX.sym("A", NX * NX), SX.sym("B", NX * NU), SX.sym("c", NX)
    P1, s1 = SX.sym("P1", NX * NX), SX.sym("s1", NX)
    uk = ca.reshape(K_vec, NU, NX) @ xk + kk
    B2 = ca.reshape(B_vec, NX, NU)
    x1 = ca.reshape(A_vec, NX, NX) @ xk + B2 @ uk + ck
    grad = r * (uk - ur) + B2.T @ (ca.reshape(P1, NX, NX) @ x1 + s1)  # ∂L/∂u_k; costate = ∇V_{k+1}
    forward = ca.Function("rti_forward", [xk, K_vec, kk, A_vec, B_vec, ck, P1, s1, ur, cst], [x1, uk, grad])
    return backward, forward


@functools.lru_cache(maxsize=8)
def build_rti_function(horizon: int, dt: float) -> Any:
    """``rti_qp(x0, Xbar, Ubar, const, Xref, Uref, mask_lo, mask_hi) -> (X, U, G, A, B, C)``.

    Matrices are column-per-node: ``Xbar`` is 6 x (N+1), ``Ubar`` 4 x N. ``G``
    is the gradient of the Lagrangian w.r.t. the thrust (zero on free entries,
    minus the bound multiplier on fixed ones); ``A, B, C`` the linearisation.
    A pure function of its arguments, memoised: building the graph costs ~60 ms,
    which a sweep would otherwise pay for every run's controller (the casadi
    Function is immutable; the solvers bind their own buffers to its library).
    """
    import casadi as ca

    N = horizon
    backward, forward = _stage_functions(ca, dt)
    MX = ca.MX
    x0, cst = MX.sym("x0", NX), MX.sym("const", N_CONST)
    Xb, Ub = MX.sym("Xbar", NX, N + 1), MX.sym("Ubar", NU, N)
    XR, UR = MX.sym("Xref", NX, N + 1), MX.sym("Uref", NU, N)
    MLO, MHI = MX.sym("mask_lo", NU, N), MX.sym("mask_hi", NU, N)
    qN = cst[15:21]
    rev = list(range(N - 1, -1, -1))
    P_N = ca.vec(ca.diag(qN))
    s_N = -qN * XR[:, N]
    sweep = backward.mapaccum("rti_backward_sweep", N, [0, 1], [0, 1])
    Ps, ss, Ks, ks, As, Bs, Cs = sweep(P_N, s_N, Xb[:, rev], Ub[:, rev], ca.repmat(cst, 1, N), XR[:, rev],
                                       UR[:, rev], MLO[:, rev], MHI[:, rev])
    P_next = ca.horzcat(Ps[:, rev[1:]], P_N)  # P_{k+1} for k = 0..N-1
    s_next = ca.horzcat(ss[:, rev[1:]], s_N)
    As, Bs, Cs = As[:, rev], Bs[:, rev], Cs[:, rev]
    roll = forward.mapaccum("rti_forward_sweep", N)
    Xs, Us, Gs = roll(x0, Ks[:, rev], ks[:, rev], As, Bs, Cs, P_next, s_next, UR, ca.repmat(cst, 1, N))
    outs = [ca.horzcat(x0, Xs), Us, Gs, As, Bs, Cs]
    return ca.Function(f"fk_rti_qp_n{N}", [x0, Xb, Ub, cst, XR, UR, MLO, MHI], [ca.densify(o) for o in outs],
                       ["x0", "Xbar", "Ubar", "const", "Xref", "Uref", "mask_lo", "mask_hi"],
                       ["X", "U", "G", "A", "B", "C"])


#: C loop over the pending runs of a batch (:mod:`.rti_batch`); FK_RTI is the generated function, FK_N its horizon.
_BATCH_SOURCE = r"""
CASADI_SYMBOL_EXPORT int FK_RTI_batch(int n, const int* run, const double* x0, const double* xb, const double* ub,
                                      const double* cst, const double* xr, const double* ur, const double* mlo,
                                      const double* mhi, double* X, double* U, double* G, double* A, double* B,
                                      double* C, int* flag) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  int k, bad = 0;
  FK_RTI_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  {
    const casadi_real* arg[sz_arg > 8 ? sz_arg : 8];
    casadi_real* res[sz_res > 6 ? sz_res : 6];
    casadi_int iw[sz_iw > 1 ? sz_iw : 1];
    casadi_real w[sz_w > 1 ? sz_w : 1];
    for (k = 0; k < n; ++k) {
      long j = run[k];
      arg[0] = x0 + 6 * j; arg[1] = xb + 6 * (FK_N + 1) * j; arg[2] = ub + 4 * FK_N * j; arg[3] = cst + 33 * j;
      arg[4] = xr + 6 * (FK_N + 1) * j; arg[5] = ur + 4 * FK_N * j; arg[6] = mlo + 4 * FK_N * j;
      arg[7] = mhi + 4 * FK_N * j;
      res[0] = X + 6 * (FK_N + 1) * j; res[1] = U + 4 * FK_N * j; res[2] = G + 4 * FK_N * j;
      res[3] = A + 36 * FK_N * j; res[4] = B + 24 * FK_N * j; res[5] = C + 6 * FK_N * j;
      flag[k] = FK_RTI(arg, res, iw, w, 0);
      if (flag[k]) bad = 1;
    }
  }
  return bad;
}
"""


def rti_library_source(fn: Any, horizon: int) -> str:
    """The C appended to ``fn``'s generated code (``build_rti_function(horizon, dt)``): the batch entry
    ``<name>_batch``, so the single solver and every batch share one compiled library."""
    return _BATCH_SOURCE.replace("FK_RTI", fn.name()).replace("FK_N", str(horizon))


class RTISolver:
    """Buffers, warm start and the active-set loop around the compiled RTI QP function.

    :meth:`solve` returns ``(U, X, info)`` for the measured state and the
    reference window; it never raises on a numerical failure (``info["ok"]``
    is False instead). ``compiled`` tells whether the C library is in use.
    """

    def __init__(self, params: VesselParams, settings: NMPCSettings, cache_dir: Path | None = None, *,
                 f_max: float) -> None:
        N = settings.horizon
        self.N, self.settings, self.cache_dir = N, settings, cache_dir
        self._lb, self._ub = -f_max, f_max
        self._x0 = np.zeros(NX)
        self._Xb, self._Ub = np.zeros((N + 1, NX)), np.zeros((N, NU))
        self._const = np.concatenate([params.to_vector(), settings.q, settings.q_terminal, settings.r,
                                      np.full(NU, -f_max), np.full(NU, f_max)])
        self._XR, self._UR = np.zeros((N + 1, NX)), np.tile(np.asarray(settings.u_ref), (N, 1))
        self._mlo, self._mhi = np.zeros((N, NU)), np.zeros((N, NU))
        self._X, self._U, self._G = np.zeros((N + 1, NX)), np.zeros((N, NU)), np.zeros((N, NU))
        self._A, self._B, self._C = np.zeros((N, NX * NX)), np.zeros((N, NX * NU)), np.zeros((N, NX))
        fn = build_rti_function(N, settings.dt)
        self._fn = numeric_function(
            fn, [self._x0, self._Xb, self._Ub, self._const, self._XR, self._UR, self._mlo, self._mhi],
            [self._X, self._U, self._G, self._A, self._B, self._C], settings.compile, cache_dir,
            extra_source=rti_library_source(fn, N))
        self.compiled = self._fn.compiled
        self._inv_r = 1.0 / np.asarray(settings.r)
        self._n_active = 0
        self._fallback_qp: SparseLQ | None = None
        self._warm = False

    def reset(self) -> None:
        self._warm = False

    def solve(self, x0: np.ndarray, xref: np.ndarray, uref: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray, dict]:
        """One RTI step from the measured state ``x0`` towards ``xref`` (N+1, 6) and ``uref`` (N, 4)."""
        self._x0[:] = x0
        if uref is not None:
            self._UR[:] = uref
        iterations = 1
        if not self._warm:
            self._Xb[:] = x0
            self._Ub[:] = self._UR
            self._mlo[:] = 0.0
            self._mhi[:] = 0.0
            self._n_active = 0
            iterations = self.settings.warmup_iter
        else:  # the previous plan, shifted, made continuous in heading with the measurement
            turns = round((x0[2] - self._Xb[0, 2]) / _TWO_PI)
            if turns:
                self._Xb[:, 2] += turns * _TWO_PI
        info = {"qp_iter": 0, "qp": "riccati"}
        for it in range(iterations):
            self._XR[:] = xref
            self._XR[:, 2] = align_angles(xref[:, 2], self._Xb[:, 2])
            ok, reason = self._solve_qp(info)
            if not ok:
                self._warm = False
                return self._U, self._X, {**info, "ok": False, "reason": reason}
            if it + 1 < iterations:
                self._Xb[:] = self._X
                self._Ub[:] = self._U
        # shifted warm start: primal (states, thrusts) and dual (the active set of the thrust bounds)
        self._Xb[:-1] = self._X[1:]
        self._Xb[-1] = self._X[-1]
        self._Ub[:-1] = self._U[1:]
        self._Ub[-1] = self._U[-1]
        if self._n_active:
            self._mlo[:-1] = self._mlo[1:]
            self._mhi[:-1] = self._mhi[1:]
            self._n_active = int(self._mlo.sum() + self._mhi.sum())
        self._warm = True
        info["active_bounds"] = self._n_active
        return self._U, self._X, {**info, "ok": True}

    def _solve_qp(self, info: dict) -> tuple[bool, str]:
        lb, ub = self._lb, self._ub
        for _ in range(self.settings.active_set_iter):
            info["qp_iter"] += 1
            if self._fn() != 0:
                return False, "QP evaluation failed"
            u_max, u_min = self._U.max(), self._U.min()
            # x_N depends on every earlier node: a NaN anywhere reaches it
            if not (math.isfinite(u_max) and math.isfinite(u_min) and math.isfinite(self._X[-1].sum())):
                return False, "QP returned non-finite values"
            if self._n_active == 0:
                # no bound fixed: the multipliers are zero, the active set changes iff a bound is violated
                if u_max <= ub + _TOL and u_min >= lb - _TOL:
                    if u_max > ub or u_min < lb:
                        np.clip(self._U, lb, ub, out=self._U)
                    return True, ""
                hi, lo = self._U > ub + _TOL, self._U < lb - _TOL
            else:
                trial = self._U - self._G * self._inv_r
                hi, lo = trial > ub + _TOL, trial < lb - _TOL
                if np.array_equal(hi, self._mhi > 0.5) and np.array_equal(lo, self._mlo > 0.5):
                    np.clip(self._U, lb, ub, out=self._U)
                    return True, ""
            self._mhi[:] = hi
            self._mlo[:] = lo
            self._n_active = int(hi.sum() + lo.sum())
        return self._solve_fallback_qp(info)

    def _solve_fallback_qp(self, info: dict) -> tuple[bool, str]:
        if self._fallback_qp is None:
            self._fallback_qp = SparseLQ(self.N, self._const, self.settings)
        info["qp"] = "osqp"
        ok, reason, X, U = self._fallback_qp.solve(self._x0, self._XR, self._UR, self._A, self._B, self._C)
        if ok and X is not None and U is not None:
            self._X[:], self._U[:] = X, U
            self._mhi[:] = U >= self._ub - 1e-6
            self._mlo[:] = U <= self._lb + 1e-6
            self._n_active = int(self._mlo.sum() + self._mhi.sum())
        return ok, reason


class SparseLQ:
    """The RTI's second line: the same LQ problem as a sparse QP in OSQP.

    Used only when the active-set loop does not settle. Variables
    ``z = [x_0 … x_N, u_0 … u_{N-1}]``; rows: the initial state, the
    linearised dynamics ``x_{k+1} − A_k x_k − B_k u_k = c_k`` and the thrust
    bounds. The sparsity pattern (dense A_k, B_k blocks, explicit zeros kept)
    is fixed, so OSQP is set up once and only its values are updated.
    """

    def __init__(self, horizon: int, const: np.ndarray, settings: NMPCSettings) -> None:
        import osqp
        import scipy.sparse as sp

        N = horizon
        self.N = N
        n_x, n_u = NX * (N + 1), NU * N
        self._n_x = n_x
        q, qN, r = const[9:15], const[15:21], const[21:25]
        self._lb, self._ub = const[25:29], const[29:33]
        self._w = np.concatenate([np.tile(q, N), qN, np.tile(r, N)])
        # (row, column, tag); tag: -1 constant +1, >= 0 index into the value vector
        entries: list[tuple[int, int, int]] = [(i, i, -1) for i in range(NX)]  # x_0 = x0
        for k in range(N):
            base = NX * (k + 1)
            for i in range(NX):
                entries.append((base + i, NX * (k + 1) + i, -1))
                for j in range(NX):  # -A_k[i, j], column major in the value vector
                    entries.append((base + i, NX * k + j, k * NX * NX + j * NX + i))
                for j in range(NU):
                    entries.append((base + i, n_x + NU * k + j, N * NX * NX + k * NX * NU + j * NX + i))
        entries += [(n_x + j, n_x + j, -1) for j in range(n_u)]
        rows, cols, tags = (list(c) for c in zip(*entries))
        n_rows = n_x + n_u
        order = sp.csc_matrix((np.arange(1, len(rows) + 1, dtype=float), (rows, cols)), shape=(n_rows, n_x + n_u))
        perm = order.data.astype(int) - 1
        self._tags = np.asarray(tags)[perm]
        self._values = np.zeros(N * NX * NX + N * NX * NU)
        Ax = self._assemble()
        A = sp.csc_matrix((Ax, order.indices, order.indptr), shape=order.shape)
        P = sp.diags(self._w).tocsc()
        self._l = np.concatenate([np.zeros(n_x), np.tile(self._lb, N)])
        self._u = np.concatenate([np.zeros(n_x), np.tile(self._ub, N)])
        self._solver = osqp.OSQP()
        self._solver.setup(P, np.zeros(n_x + n_u), A, self._l, self._u, verbose=False, eps_abs=1e-7,
                           eps_rel=1e-7, polishing=True, warm_starting=True, max_iter=20000)

    def _assemble(self) -> np.ndarray:
        Ax = np.ones(self._tags.size)
        idx = self._tags >= 0
        Ax[idx] = -self._values[self._tags[idx]]
        return Ax

    def solve(self, x0: np.ndarray, XR: np.ndarray, UR: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray
              ) -> tuple[bool, str, np.ndarray | None, np.ndarray | None]:
        """Solve with the linearisation ``A`` (N, 36), ``B`` (N, 24), ``C`` (N, 6); returns (ok, reason, X, U)."""
        N, n_x = self.N, self._n_x
        self._values[: N * NX * NX] = A.ravel()
        self._values[N * NX * NX:] = B.ravel()
        self._l[:NX] = x0
        self._u[:NX] = x0
        self._l[NX:n_x] = C.ravel()
        self._u[NX:n_x] = C.ravel()
        ref = np.concatenate([XR.ravel(), UR.ravel()])
        self._solver.update(q=-self._w * ref, l=self._l, u=self._u, Ax=self._assemble())
        res = self._solver.solve(raise_error=False)
        status = str(res.info.status)
        if res.info.status_val != 1 or res.x is None or not np.all(np.isfinite(res.x)):
            return False, f"OSQP: {status}", None, None
        X = res.x[:n_x].reshape(N + 1, NX)
        U = np.clip(res.x[n_x:].reshape(N, NU), self._lb, self._ub)
        return True, "", X, U
