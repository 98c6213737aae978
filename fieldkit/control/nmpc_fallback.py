"""The RTI's second line: the same LQ problem as a sparse QP in OSQP.

Used only when the active-set loop of :mod:`fieldkit.control.nmpc_rti` does
not settle. Variables ``z = [x_0 … x_N, u_0 … u_{N-1}]``; rows: the initial
state, the linearised dynamics ``x_{k+1} − A_k x_k − B_k u_k = c_k`` and the
thrust bounds. The sparsity pattern (dense A_k, B_k blocks, explicit zeros
kept) is fixed, so OSQP is set up once and only its values are updated.
"""

from __future__ import annotations

import numpy as np

from fieldkit.control.nmpc_settings import NMPCSettings

__all__ = ["SparseLQ"]

NX, NU = 6, 4


class SparseLQ:
    """OSQP on the multiple-shooting LQ problem of one RTI step."""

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
        rows, cols, tags = [], [], []  # tag: -1 constant +1, -2 constant -1 (unused), >= 0 index into values
        for i in range(NX):  # x_0 = x0
            rows.append(i), cols.append(i), tags.append(-1)
        for k in range(N):
            base = NX * (k + 1)
            for i in range(NX):
                rows.append(base + i), cols.append(NX * (k + 1) + i), tags.append(-1)
                for j in range(NX):  # -A_k[i, j], column major in the value vector
                    rows.append(base + i), cols.append(NX * k + j), tags.append(k * NX * NX + j * NX + i)
                for j in range(NU):
                    rows.append(base + i), cols.append(n_x + NU * k + j)
                    tags.append(N * NX * NX + k * NX * NU + j * NX + i)
        for j in range(n_u):
            rows.append(n_x + j), cols.append(n_x + j), tags.append(-1)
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

    def solve(self, x0, XR, UR, A, B, C) -> tuple[bool, str, np.ndarray, np.ndarray]:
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
