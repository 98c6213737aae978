"""The tube filter's QP (paper eq. 24): compiled, with OSQP as the reference and the fallback.

By default (``[cbf] qp = "compiled"``) barrier, hard QP and relaxed QP run in
one compiled call that solves them exactly (:mod:`.cbf_kkt`); OSQP solves a
step when no compiler is found, with ``qp = "osqp"``, and for a step the
compiled filter finds no KKT point for. tests/test_cbf_compiled.py keeps the
two within 1e-6 N on recorded states.

Two OSQP problems share the constraint rows; both are set up once (the
relaxed one on first need) and only their values change:

- the hard QP, ``z = f``: min ½‖f − f_in‖²_W s.t. the two barrier rows and
  the thrust bounds — the filter of the paper, solved every step;
- the relaxed QP, ``z = [f, δ₁, δ₂]``: the same with slacks on the barrier
  rows at the exact-penalty price ρ·Σδ_i (ρ larger than any multiplier the
  thrust box allows, so δ = 0 whenever the hard QP is feasible), solved only
  when the hard one is not. Its steps are *relaxed* steps.

The barrier rows are scaled to unit ‖G_i‖, so the slack is in newtons.
Always the solver status is checked; a QP that fails outright never crashes
a run: the saturated inner thrust passes and the step counts as relaxed.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fieldkit.compile.codecache import numeric_function
from fieldkit.control.barriers import N_CBF_CONST, build_hocbf
from fieldkit.control.cbf_kkt import HARD, SOFT, TubeFilterC
from fieldkit.errors import CompileError, ControllerError

if TYPE_CHECKING:
    from pathlib import Path

    from fieldkit.control.cbf_settings import CBFSettings
    from fieldkit.model.params import VesselParams

__all__ = ["TubeQP", "FAST_PATH_OSQP", "fast_path_supported"]

_INF = np.inf
_SOLVED = (1, 2)  # OSQP_SOLVED, OSQP_SOLVED_INACCURATE
#: OSQP releases (major.minor) whose private compiled solver object ``OSQP._solver`` the fast path of
#: :func:`_update_solve` was checked against (tests/test_cbf.py, tests/test_structure.py). Any other
#: release uses the public ``update``/``solve``; a test fails until the new release is checked and added.
FAST_PATH_OSQP: tuple[str, ...] = ("1.0", "1.1")
_FAST_OSQP = True  # False forces the public API (tests compare both paths)
_FAST_METHODS = ("update_data_vec", "update_data_mat", "solve")


def fast_path_supported(solver: Any) -> bool:
    """Whether ``solver`` (a set-up ``osqp.OSQP``) is from a checked release and exposes the private solver.

    Checks the installed OSQP version against :data:`FAST_PATH_OSQP` and the private
    object's methods, so an OSQP release that changes its internals falls back to the
    public API instead of failing.
    """
    import osqp

    version = ".".join(str(getattr(osqp, "__version__", "")).split(".")[:2])
    ext = getattr(solver, "_solver", None)
    return version in FAST_PATH_OSQP and ext is not None and all(hasattr(ext, m) for m in _FAST_METHODS)


def _rows(sp: Any, n_slack: int) -> tuple[Any, np.ndarray]:
    """Constraint pattern: rows 0-1 barrier (dense in f, identity in δ), 2-5 thrust bounds, then δ >= 0."""
    A = np.zeros((6 + n_slack, 4 + n_slack))
    A[0:2, :4] = 1.0  # pattern only; values set each step
    A[2:6, :4] = np.eye(4)
    if n_slack:
        A[0, 4] = A[1, 5] = 1.0
        A[6:8, 4:6] = np.eye(2)
    A_csc = sp.csc_matrix(A)
    g_idx = np.array([A_csc.indptr[j] + i for j in range(4) for i in range(2)])  # order (j, i)
    return A_csc, g_idx


class TubeQP:
    """Barrier evaluation (compiled casadi) and the hard/relaxed QPs (OSQP)."""

    def __init__(self, barrier: Any, params: VesselParams, settings: CBFSettings, cache_dir: Path | None = None,
                 f_max: float | None = None) -> None:
        fn, degree = build_hocbf(barrier, params, n_gains=len(settings.k))
        self.relative_degree = degree
        self.barrier, self.settings = barrier, settings
        gains = list(settings.k) + [settings.k[-1]] * (4 - len(settings.k))
        self._const = np.concatenate([[settings.c, settings.w_bar, settings.w_bar_yaw], gains, params.to_vector()])
        if self._const.size != N_CBF_CONST:
            raise ControllerError("internal: HOCBF constant layout mismatch")
        self._x, self._theta = np.zeros(6), np.zeros(barrier.n_theta)
        self._a, self._G, self._margin, self._b = np.zeros(2), np.zeros((4, 2)), np.zeros(2), np.zeros(2)
        self._hocbf, self._cache_dir = fn, cache_dir
        self._fn: Any = None  # the barrier alone, for OSQP: bound on first need (one compile less when unused)
        self.f_max = fm = params.f_max if f_max is None else float(f_max)
        w = settings.qp_weights(params)
        self._w, self._w_list = w, w.tolist()
        self._rho = settings.slack_penalty * float(w.max()) * 4.0 * fm
        self._l_box = [-fm] * 4
        # OSQP (and scipy.sparse, 0.4 s of a worker's start) is set up on first need: the compiled filter
        # leaves it few steps or none; a fresh OSQP starts from zero, as reset() puts it
        self._hard: Any = None
        self._fast = False
        self._soft: Any = None
        self._c_filter = self._compiled_filter(fn, cache_dir) if settings.qp == "compiled" else None
        self.compiled_qp = self._c_filter is not None
        if self._c_filter is None:
            self._bind_barrier()
        self.osqp_steps = 0  # steps the compiled filter left to OSQP (no KKT point found)

    def _bind_barrier(self) -> Any:
        self._fn = numeric_function(self._hocbf, [self._x, self._theta, self._const],
                                    [self._a, self._G, self._margin, self._b], self.settings.compile, self._cache_dir)
        return self._fn

    def _compiled_filter(self, fn: Any, cache_dir: Path | None) -> TubeFilterC | None:
        """Barrier + both QPs in one compiled call (:mod:`.cbf_kkt`); None (OSQP) without a compiler."""
        if self.settings.compile == "never":
            return None
        self._qp_const = np.concatenate([self._w, [self.f_max, self._rho, 1e-3 * float(self._w.min())]])
        self._f_in, self._f_out, self._out = np.zeros(4), np.zeros(4), np.zeros(4)
        try:
            return TubeFilterC(fn, self._x, self._theta, self._const, self._qp_const, self._f_in, self._f_out,
                               self._out, cache_dir)
        except (CompileError, OSError) as err:
            if self.settings.compile == "always":
                raise CompileError(f"cannot compile the tube filter: {err}") from err
            warnings.warn(f"the tube filter runs on OSQP (slower than the compiled filter): {err}", RuntimeWarning,
                          stacklevel=4)
            return None

    def _setup_hard(self) -> Any:
        import osqp
        import scipy.sparse as sp

        self._osqp, self._sp, fm = osqp, sp, self.f_max
        A, self._g_idx = _rows(sp, 0)
        self._Ax = A.data.copy()
        l, u = np.array([0.0, 0.0, *self._l_box]), np.array([_INF, _INF, *([fm] * 4)])
        # no polishing on the hard QP: OSQP prints a line when polishing finds no active set, the usual case
        self._hard = osqp.OSQP()
        self._hard.setup(sp.diags(self._w).tocsc(), np.zeros(4), A, l, u, verbose=False, eps_abs=self.settings.eps,
                         eps_rel=self.settings.eps, polishing=False, warm_starting=True, max_iter=2000,
                         check_termination=1)
        self._fast = _FAST_OSQP and fast_path_supported(self._hard)
        return self._hard

    def _setup_soft(self) -> None:
        sp, fm = self._sp, self.f_max
        A, self._g_idx_soft = _rows(sp, 2)
        self._Ax_soft = A.data.copy()
        q = np.concatenate([np.zeros(4), [self._rho, self._rho]])
        l = np.array([0.0, 0.0, *([-fm] * 4), 0.0, 0.0])
        u = np.array([_INF, _INF, *([fm] * 4), _INF, _INF])
        eps_slack = 1e-3 * float(self._w.min())
        P = sp.diags(np.concatenate([self._w, [eps_slack, eps_slack]])).tocsc()
        self._soft = self._osqp.OSQP()
        self._soft.setup(P, q, A, l, u, verbose=False, eps_abs=self.settings.eps,
                         eps_rel=self.settings.eps, polishing=True, warm_starting=True, max_iter=4000,
                         check_termination=1)

    def reset(self) -> None:
        if self._hard is not None:
            self._hard.warm_start(x=np.zeros(4), y=np.zeros(6))

    def filter(self, t: float, x: np.ndarray, ref: Any, f_in: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """The filtered thrust for state ``x`` and inner thrust ``f_in``, and what the step did.

        One compiled call (:mod:`.cbf_kkt`) when it is built; OSQP (:meth:`filter_osqp`) otherwise and
        for a step the compiled filter finds no KKT point for.
        """
        self._x[:] = x
        if self._theta.size:
            self._theta[:] = self.barrier.parameters(t, x, ref)
        if self._c_filter is not None:
            self._f_in[:] = f_in
            if self._c_filter() != 0:
                raise ControllerError("evaluating the tube barrier failed")
            out = self.compiled_info(self._out.tolist())
            if out is not None:
                return self._f_out.copy(), out
            self.osqp_steps += 1
        return self.filter_osqp(t, x, ref, f_in)

    def compiled_info(self, out: list[float]) -> dict[str, Any] | None:
        """What a step of the compiled filter did, from its ``out = [status, slack, barrier, correction]``;
        None when it found no KKT point (the step goes to OSQP)."""
        status, slack, barrier, correction = out
        if status == HARD:
            return {"relaxed": False, "slack": 0.0, "barrier": barrier, "correction": correction,
                    "qp_status": "solved"}
        if status == SOFT:
            return {"relaxed": slack > self.settings.relax_tol, "slack": slack, "barrier": barrier,
                    "correction": correction, "qp_status": "relaxed"}
        return None

    def filter_osqp(self, t: float, x: np.ndarray, ref: Any, f_in: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """:meth:`filter` by the barrier function and OSQP: the reference, and the compiled filter's fallback."""
        self._x[:] = x
        if self._theta.size:
            self._theta[:] = self.barrier.parameters(t, x, ref)
        if (self._fn or self._bind_barrier())() != 0:
            raise ControllerError("evaluating the tube barrier failed")
        hard = self._hard or self._setup_hard()
        G = self._G.tolist()  # [j][i] = ∂(constraint i)/∂f_j
        a, margin = self._a.tolist(), self._margin.tolist()
        inv, lows = [0.0, 0.0], [0.0, 0.0]
        for i in (0, 1):
            norm = math.sqrt(G[0][i] ** 2 + G[1][i] ** 2 + G[2][i] ** 2 + G[3][i] ** 2)
            inv[i] = 1.0 / norm if norm > 1e-9 else 0.0
            lows[i] = (margin[i] - a[i]) * (inv[i] if norm > 1e-9 else 1.0)
        g_vals = [G[j][i] * inv[i] for j in range(4) for i in (0, 1)]
        fm = self.f_max
        f_list = f_in.tolist()
        f_ref = [min(max(v, -fm), fm) for v in f_list] if math.isfinite(sum(f_list)) else [0.0] * 4
        q = [-w * v for w, v in zip(self._w_list, f_ref)]
        barrier = min(self._b.tolist())
        self._Ax[self._g_idx] = g_vals
        status, z = _update_solve(hard, np.array(q), np.array(lows + self._l_box), self._Ax, self._fast)
        relaxed, slack = False, 0.0
        if status in _SOLVED and z is not None and math.isfinite(sum(z)):
            qp_status = "solved"
        else:
            z, slack, qp_status = self._solve_soft(q, lows, g_vals)
            if z is None:  # never a crash, never NaN: the saturated inner thrust, counted as relaxed
                return np.array(f_ref), {"relaxed": True, "slack": float("nan"), "barrier": barrier,
                                         "correction": 0.0, "qp_status": qp_status}
            relaxed = slack > self.settings.relax_tol
        f = [min(max(v, -fm), fm) for v in z[:4]]
        correction = math.sqrt(sum((u - v) ** 2 for u, v in zip(f, f_ref)))
        return np.array(f), {"relaxed": relaxed, "slack": slack, "barrier": barrier, "correction": correction,
                             "qp_status": qp_status}

    def _solve_soft(self, q: list[float], lows: list[float], g_vals: list[float]
                    ) -> tuple[list[float] | None, float, str]:
        if self._soft is None:
            self._setup_soft()
        self._Ax_soft[self._g_idx_soft] = g_vals
        status, z = _update_solve(self._soft, np.array(q + [self._rho, self._rho]),
                                  np.array(lows + self._l_box + [0.0, 0.0]), self._Ax_soft, self._fast)
        if status not in _SOLVED or z is None or not math.isfinite(sum(z)):
            return None, float("nan"), f"OSQP status {status}"
        return z, max(z[4], z[5], 0.0), "relaxed"


def _update_solve(solver: Any, q: np.ndarray, l: np.ndarray, Ax: np.ndarray, fast: bool = False
                  ) -> tuple[int, list[float] | None]:
    """Update q, l and the values of A, solve, return (status value, solution as a list).

    The public ``update``/``solve`` by default. OSQP's Python wrapper spends much of
    each call on bookkeeping for derivatives and on copying its info into a namespace,
    which for this 4-variable QP outweighs the solve; with ``fast`` (only for the
    releases :func:`fast_path_supported` accepts) the calls the wrapper makes are made
    directly on its compiled solver object. tests/test_cbf.py checks that both paths
    give the same solution; ``scripts/bench_controllers.py`` times both.
    """
    if fast:
        ext = solver._solver
        ext.update_data_vec(q=q, l=l, u=None)
        ext.update_data_mat(P_x=None, P_i=None, A_x=Ax, A_i=None)
        ext.solve()
        x = ext.solution.x
        return int(ext.info.status_val), (x.tolist() if x is not None else None)
    solver.update(q=q, l=l, Ax=Ax)
    res = solver.solve(raise_error=False)
    return int(res.info.status_val), (res.x.tolist() if res.x is not None else None)
