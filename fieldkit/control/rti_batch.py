"""The RTI step of many runs at once: one compiled call over the batch, the active-set loop on arrays.

:class:`BatchedRTI` holds the warm starts of ``R`` runs as arrays with one
row per run (``(R, N+1, 6)`` plans, ``(R, N, 4)`` thrusts and bound masks) and
solves every run's QP of a control step with one ctypes call: a C loop over
the runs (appended to casadi's generated code of
:func:`~fieldkit.control.nmpc_rti.build_rti_function`: the one library of the
single solver serves any batch size) that evaluates the Riccati sweep of the runs still pending.
The active-set loop of :class:`~fieldkit.control.nmpc_rti.RTISolver` runs on
the arrays: each iteration evaluates only the runs whose active set has not
settled; the tests of a run are those of the single solver, element for
element, so a run of the batch takes the same steps as the run alone.

Everything else goes to the run's own :class:`RTISolver` (the reference and
the fallback), started from the same warm start: a cold step (the first one,
or after a failure: the warm-up iterations), a non-finite or failed
evaluation, an active set that does not settle in ``active_set_iter``
iterations (the solver's OSQP fallback). Its status is the run's status.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fieldkit.compile.codecache import compile_function
from fieldkit.control.horizon import align_angles
from fieldkit.control.nmpc_rti import _TOL, N_CONST, NU, NX, RTISolver, build_rti_function, rti_library_source

__all__ = ["BatchedRTI", "rti_batch_key"]

_TWO_PI = 2.0 * math.pi



def rti_batch_key(solver: Any) -> tuple | None:
    """What runs must share to be solved in one batch (horizon, step, iteration limits), or None: not batchable.

    Batchable is the compiled RTI solver without feed-forward (its thrust reference is per run and step).
    """
    if not isinstance(solver, RTISolver) or not solver.compiled or solver.settings.feedforward:
        return None
    s = solver.settings
    return (s.horizon, s.dt, s.active_set_iter, s.warmup_iter)


class BatchedRTI:
    """The RTI solvers of ``R`` runs (all with one :func:`rti_batch_key`) stepped together.

    Raises :class:`~fieldkit.errors.CompileError` when the batch loop cannot be compiled.
    """

    def __init__(self, solvers: Sequence[RTISolver], cache_dir: Path | None = None) -> None:
        self.solvers = list(solvers)
        s0 = self.solvers[0]
        R, N = len(self.solvers), s0.N
        self.R, self.N, self._iters = R, N, s0.settings.active_set_iter
        self.x0 = np.zeros((R, NX))
        self.Xb, self.Ub = np.zeros((R, N + 1, NX)), np.zeros((R, N, NU))
        self._const = np.ascontiguousarray([s._const for s in self.solvers], dtype=float)
        if self._const.shape != (R, N_CONST):
            raise ValueError("internal: RTI constant layout mismatch")
        self.XR, self.UR = np.zeros((R, N + 1, NX)), np.ascontiguousarray([s._UR for s in self.solvers])
        self.mlo, self.mhi = np.zeros((R, N, NU)), np.zeros((R, N, NU))
        self.X, self.U, self.G = np.zeros((R, N + 1, NX)), np.zeros((R, N, NU)), np.zeros((R, N, NU))
        self._A, self._B, self._C = np.zeros((R, N, NX * NX)), np.zeros((R, N, NX * NU)), np.zeros((R, N, NX))
        self._lb = np.array([s._lb for s in self.solvers])[:, None, None]
        self._ub = np.array([s._ub for s in self.solvers])[:, None, None]
        self._inv_r = np.array([s._inv_r for s in self.solvers])[:, None, :]
        self._run, self._flag = np.zeros(R, dtype=np.intc), np.zeros(R, dtype=np.intc)
        fn = build_rti_function(N, s0.settings.dt)
        name = fn.name()
        self._lib = ctypes.CDLL(str(compile_function(fn, cache_dir, extra_source=rti_library_source(fn, N))))
        entry = getattr(self._lib, f"{name}_batch")
        entry.argtypes = [ctypes.c_int] + [ctypes.c_void_p] * 16
        entry.restype = ctypes.c_int
        self._entry = entry
        self._ptrs = tuple(b.ctypes.data for b in (self._run, self.x0, self.Xb, self.Ub, self._const, self.XR,
                                                    self.UR, self.mlo, self.mhi, self.X, self.U, self.G, self._A,
                                                    self._B, self._C, self._flag))
        self.reset()

    def reset(self) -> None:
        self.warm = np.zeros(self.R, dtype=bool)
        self.n_active = np.zeros(self.R, dtype=int)
        for s in self.solvers:
            s.reset()

    def _evaluate(self, runs: np.ndarray) -> np.ndarray:
        """Evaluate the QPs of ``runs``; a bool per run: the evaluation succeeded."""
        n = runs.size
        self._run[:n] = runs
        self._flag[:n] = 0
        self._entry(n, *self._ptrs)
        return self._flag[:n] == 0

    def solve(self, X0: np.ndarray, xref: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """One RTI step of every run from the measured states ``X0`` (R, 6) towards ``xref`` (N+1, 6).

        Returns the plans ``U`` (R, N, 4) and ``X`` (R, N+1, 6) (the batch's buffers) and one info per run,
        as :meth:`RTISolver.solve` reports it (``ok``, ``reason``, ``qp_iter``, ``qp``, ``active_bounds``).
        """
        self.x0[:] = X0
        warm = self.warm
        # the previous plan, shifted, made continuous in heading with the measurement (warm runs)
        turns = np.where(warm, np.round((self.x0[:, 2] - self.Xb[:, 0, 2]) / _TWO_PI), 0.0)
        self.Xb[:, :, 2] += (turns * _TWO_PI)[:, None]
        self.XR[:] = xref
        self.XR[:, :, 2] = align_angles(xref[:, 2], self.Xb[:, :, 2])
        mlo0, mhi0, n_active0 = self.mlo.copy(), self.mhi.copy(), self.n_active.copy()
        qp_iter = np.zeros(self.R, dtype=int)
        done = np.zeros(self.R, dtype=bool)
        pending = np.flatnonzero(warm)
        rare = [int(j) for j in np.flatnonzero(~warm)]
        for _ in range(self._iters):
            if not pending.size:
                break
            good = self._evaluate(pending)
            rows = self._rows(pending)  # every run (the common case): views instead of gathered copies
            qp_iter[rows] += 1
            U, Xl = self.U[rows], self.X[rows, -1]
            good &= np.isfinite(U).all(axis=(1, 2)) & np.isfinite(Xl.sum(axis=1))
            if not good.all():
                rare.extend(int(j) for j in pending[~good])
                pending = pending[good]
                U = U[good]
                rows = pending
            trial = np.where((self.n_active[rows] > 0)[:, None, None], U - self.G[rows] * self._inv_r[rows], U)
            hi, lo = trial > self._ub[rows] + _TOL, trial < self._lb[rows] - _TOL
            settled = ((hi == (self.mhi[rows] > 0.5)).all(axis=(1, 2))
                       & (lo == (self.mlo[rows] > 0.5)).all(axis=(1, 2)))
            done[pending[settled]] = True
            moving = pending[~settled]
            self.mhi[moving] = hi[~settled]
            self.mlo[moving] = lo[~settled]
            self.n_active[moving] = (hi[~settled].sum(axis=(1, 2)) + lo[~settled].sum(axis=(1, 2)))
            pending = moving
        rare.extend(int(j) for j in pending)  # the active set did not settle: the solver's OSQP fallback
        self._finish(np.flatnonzero(done))
        infos: list[dict[str, Any]] = [{"qp_iter": int(qp_iter[j]), "qp": "riccati", "ok": True,
                                        "active_bounds": int(self.n_active[j])} if done[j] else {}
                                       for j in range(self.R)]
        for j in rare:
            self.mlo[j], self.mhi[j], self.n_active[j] = mlo0[j], mhi0[j], n_active0[j]
            infos[j] = self._solve_alone(j, xref)
        return self.U, self.X, infos

    def _rows(self, runs: np.ndarray) -> np.ndarray | slice:
        """``runs`` (ascending, distinct) as an index: a slice when it is every run of the batch."""
        return slice(None) if runs.size == self.R else runs

    def _finish(self, runs: np.ndarray) -> None:
        """Clip the settled runs' thrusts and shift their warm start (primal and dual) by one step."""
        d = self._rows(runs)
        self.U[d] = np.clip(self.U[d], self._lb[d], self._ub[d])
        self.Xb[d, :-1] = self.X[d, 1:]
        self.Xb[d, -1] = self.X[d, -1]
        self.Ub[d, :-1] = self.U[d, 1:]
        self.Ub[d, -1] = self.U[d, -1]
        self.mlo[d, :-1] = self.mlo[d, 1:]  # all zero where no bound is active: the shift changes nothing
        self.mhi[d, :-1] = self.mhi[d, 1:]
        self.n_active[d] = (self.mlo[d].sum(axis=(1, 2)) + self.mhi[d].sum(axis=(1, 2))).astype(int)
        self.warm[d] = True

    def _solve_alone(self, j: int, xref: np.ndarray) -> dict[str, Any]:
        """Run ``j``'s step by its own solver, from the batch's warm start of that run, and take its state back."""
        s = self.solvers[j]
        s._Xb[:], s._Ub[:], s._mlo[:], s._mhi[:] = self.Xb[j], self.Ub[j], self.mlo[j], self.mhi[j]
        s._n_active, s._warm = int(self.n_active[j]), bool(self.warm[j])
        U, X, info = s.solve(self.x0[j], xref)
        self.U[j], self.X[j] = U, X
        self.Xb[j], self.Ub[j], self.mlo[j], self.mhi[j] = s._Xb, s._Ub, s._mlo, s._mhi
        self.n_active[j], self.warm[j] = s._n_active, s._warm
        return info
