"""The controllers of a lockstep batch stepped together: ``step_batch(t, X (R, 6), ref) -> (F (R, 4), infos)``.

:class:`ControllerBatch` takes one controller per run (each built by the
registry, with its own parameters and settings: the reference and the
fallback) and groups the runs whose controllers can share one compiled call
per control step:

- NMPC (RTI, compiled, no feed-forward) with the same horizon, step and
  iteration limits: the RTI QPs of the group in one call
  (:class:`~fieldkit.control.rti_batch.BatchedRTI`); per-run parameters,
  weights and thrust bounds are rows of a constant matrix;
- the CBF filter around such an NMPC (compiled QP, the same barrier): the
  inner NMPCs as above, then barrier and QP of every run in one call of the
  compiled filter's batch entry (:mod:`.cbf_kkt`); per-run w̄, gains, weights
  and parameters are rows of its constant matrices.

Every other controller (and a group of one) steps alone through its own
``step``. A run of a group whose batched solve does not settle or fails is
solved by its own solver from the same warm start (the RTI's warm-up,
active-set and OSQP fallbacks; the filter's OSQP), so its thrust and status
are those of the run alone. The times in a batched run's ``info``
(``solve_ms``, ``inner_ms``, ``qp_ms``) are the group's time per run.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from fieldkit.control.base import check_state
from fieldkit.control.cbf import CBFFilter
from fieldkit.control.horizon import reference_window
from fieldkit.control.nmpc import NMPCController
from fieldkit.control.rti_batch import BatchedRTI, rti_batch_key
from fieldkit.errors import CompileError, ControllerError

__all__ = ["ControllerBatch", "batch_key"]


def _check_states(X: np.ndarray, runs: int) -> np.ndarray:
    """The states ``(runs, 6)`` as floats; a bad row raises what :func:`check_state` raises for it."""
    X = np.asarray(X, dtype=float)
    if X.shape != (runs, 6):
        raise ControllerError(f"a batch of {runs} runs needs states of shape ({runs}, 6), got {X.shape}")
    if not np.isfinite(X).all():
        check_state(X[int(np.flatnonzero(~np.isfinite(X).all(axis=1))[0])])
    return X


def batch_key(controller: Any) -> tuple | None:
    """What controllers must share to be stepped in one group, or None when ``controller`` steps alone."""
    if type(controller) is NMPCController:
        key = rti_batch_key(controller._solver)
        return None if key is None else ("nmpc", key)
    if type(controller) is CBFFilter and type(controller.inner) is NMPCController:
        key = rti_batch_key(controller.inner._solver)
        s = controller.settings
        if key is None or s.qp != "compiled" or s.compile == "never" or controller._barrier_given is not None:
            return None
        return ("cbf", key, s.barrier, len(s.k))
    return None


class _NMPCGroup:
    """NMPC controllers (one :func:`batch_key`) stepped by one :class:`BatchedRTI`."""

    def __init__(self, controllers: Sequence[NMPCController]) -> None:
        self.controllers = list(controllers)
        solvers = [c._solver for c in self.controllers]
        self.rti = BatchedRTI(solvers, solvers[0].cache_dir)
        s = self.controllers[0].settings
        self.N, self.dt, self.R = s.horizon, s.dt, len(self.controllers)
        self._u_ref = np.array([c.settings.u_ref for c in self.controllers], dtype=float)
        self.reset()

    def reset(self) -> None:
        for c in self.controllers:
            c.reset()
        self.rti.reset()
        R, N = self.R, self.N
        self.steps = 0
        self.failures = np.zeros(R, dtype=int)
        self.plan_u, self.plan_x = np.zeros((R, N, 4)), np.zeros((R, N + 1, 6))
        self.has_plan, self.plan_age = np.zeros(R, dtype=bool), np.zeros(R, dtype=int)

    @property
    def window(self) -> tuple[int, float]:
        """The reference window the group's solves take: horizon and control period."""
        return self.N, self.dt

    def step_batch(self, t: float, X: np.ndarray, ref: Any, xref: np.ndarray | None = None
                   ) -> tuple[np.ndarray, list[dict[str, Any]]]:
        """The group's thrusts and infos at ``t``; ``xref`` is the reference over its :attr:`window` when the
        caller has it already (another group of the same window took it at the same ``t``)."""
        start = time.perf_counter()
        X = _check_states(X, self.R)
        if xref is None:
            xref = reference_window(ref, float(t), self.N, self.dt)
        self.steps += 1
        U, Xp, infos = self.rti.solve(X, xref)
        ok = np.array([info["ok"] for info in infos])
        F = U[:, 0].copy()
        self.plan_u[ok], self.plan_x[ok] = U[ok], Xp[ok]
        self.has_plan[ok], self.plan_age[ok] = True, 0
        for j in np.flatnonzero(~ok):
            self.failures[j] += 1
            F[j] = self._fallback_thrust(int(j))
        ms = (time.perf_counter() - start) * 1e3 / self.R
        return F, [{"status": "ok" if info["ok"] else f"fallback: {info['reason']}", "solve_ms": ms,
                    "solver": "rti", "qp_iter": info["qp_iter"], "qp": info["qp"],
                    "failures": int(self.failures[j])} for j, info in enumerate(infos)]

    def _fallback_thrust(self, j: int) -> np.ndarray:
        """:meth:`NMPCController._fallback_thrust` of run ``j`` on the group's plans."""
        self.plan_age[j] += 1
        if not self.has_plan[j] or self.plan_age[j] >= self.N:
            return self._u_ref[j].copy()
        return self.plan_u[j, self.plan_age[j]].copy()

    def sync(self) -> None:
        """Hand every run's counters and last plan to its own controller (as if it had stepped alone)."""
        for j, c in enumerate(self.controllers):
            c.steps, c.failures, c._plan_age = self.steps, int(self.failures[j]), int(self.plan_age[j])
            c._plan_u = self.plan_u[j].copy() if self.has_plan[j] else None
            c._plan_x = self.plan_x[j].copy() if self.has_plan[j] else None


class _CBFGroup:
    """CBF filters around NMPCs (one :func:`batch_key`): the inner NMPCs as a group, then one filter call."""

    def __init__(self, filters: Sequence[CBFFilter]) -> None:
        self.filters = list(filters)
        self.inner = _NMPCGroup([f.inner for f in self.filters])  # type: ignore[misc]
        R = self.R = len(self.filters)
        self.x, self.f_in, self.f_out, self.out = np.zeros((R, 6)), np.zeros((R, 4)), np.zeros((R, 4)), np.zeros((R, 4))
        self._ref: Any = None
        self._entry: Any = None
        self._qps: list[Any] = []

    def reset(self) -> None:
        for f in self.filters:
            f.reset()
        self.inner.reset()

    def _prepare(self, ref: Any) -> None:
        """Each filter's QP for ``ref``, and the batch entry when they all run the one compiled filter."""
        self._qps = [f.prepare(ref) if ref is not f._ref or f._qp is None else f._qp for f in self.filters]
        self._ref = ref
        compiled = [q._c_filter for q in self._qps]
        self._entry = None
        if all(c is not None for c in compiled) and len({c.library for c in compiled}) == 1:
            self._n_theta = int(self._qps[0]._theta.size)
            self.theta = np.zeros((self.R, max(self._n_theta, 1)))
            self.const = np.ascontiguousarray([q._const for q in self._qps], dtype=float)
            self.qp_const = np.ascontiguousarray([q._qp_const for q in self._qps], dtype=float)
            self._ptrs = tuple(b.ctypes.data for b in (self.x, self.theta, self.const, self.qp_const, self.f_in,
                                                        self.f_out, self.out))
            self._entry = compiled[0].batch_entry()

    @property
    def window(self) -> tuple[int, float]:
        return self.inner.window

    def step_batch(self, t: float, X: np.ndarray, ref: Any, xref: np.ndarray | None = None
                   ) -> tuple[np.ndarray, list[dict[str, Any]]]:
        start = time.perf_counter()
        X = _check_states(X, self.R)
        if ref is not self._ref or any(f._ref is not ref for f in self.filters):
            self._prepare(ref)
        inner_start = time.perf_counter()
        F_in, infos = self.inner.step_batch(t, X, ref, xref)
        qp_start = time.perf_counter()
        F, outs = self._filter(t, X, ref, F_in)
        end, R = time.perf_counter(), self.R
        return F, [f.record(info, out, (qp_start - inner_start) / R, (end - qp_start) / R, (end - start) / R)
                   for f, info, out in zip(self.filters, infos, outs)]

    def _filter(self, t: float, X: np.ndarray, ref: Any, F_in: np.ndarray) -> tuple[np.ndarray, list[dict]]:
        qps, F = self._qps, np.empty((self.R, 4))
        if self._entry is None:
            outs = []
            for j, qp in enumerate(qps):
                F[j], out = qp.filter(t, X[j], ref, F_in[j])
                outs.append(out)
            return F, outs
        self.x[:] = X
        if self._n_theta:
            for j, qp in enumerate(qps):
                self.theta[j, :self._n_theta] = qp.barrier.parameters(t, X[j], ref)
        self.f_in[:] = F_in
        self._entry(self.R, self._n_theta, *self._ptrs)
        F[:] = self.f_out
        outs = []
        for j, row in enumerate(self.out.tolist()):
            out = qps[j].compiled_info(row) if row[0] >= 0 else None
            if out is None:
                if row[0] >= 0:
                    qps[j].osqp_steps += 1  # no KKT point found: OSQP, as the filter alone does
                    F[j], out = qps[j].filter_osqp(t, X[j], ref, F_in[j])
                else:  # the barrier failed: the filter alone raises its error
                    F[j], out = qps[j].filter(t, X[j], ref, F_in[j])
            outs.append(out)
        return F, outs

    def sync(self) -> None:
        self.inner.sync()


class ControllerBatch:
    """One controller per run, stepped together (see the module docstring); indexable like the list given.

    Raises nothing for controllers that cannot be batched: they step alone. A group whose compiled batch
    loop cannot be built (no compiler) steps alone too.
    """

    name = "batch"

    def __init__(self, controllers: Sequence[Any]) -> None:
        self.controllers = list(controllers)
        keyed: dict[tuple, list[int]] = {}
        self._alone: list[int] = []
        for j, c in enumerate(self.controllers):
            key = batch_key(c)
            if key is None:
                self._alone.append(j)
            else:
                keyed.setdefault(key, []).append(j)
        self._groups: list[tuple[np.ndarray, Any]] = []
        for key, idx in keyed.items():
            members = [self.controllers[j] for j in idx]
            try:
                if len(idx) < 2:
                    raise CompileError("a group of one steps alone")
                group: Any = _NMPCGroup(members) if key[0] == "nmpc" else _CBFGroup(members)
            except (CompileError, OSError):
                self._alone.extend(idx)
                continue
            self._groups.append((np.asarray(idx), group))
        self._alone.sort()

    @property
    def batched_runs(self) -> int:
        """How many runs step in a group (the rest step alone)."""
        return sum(len(idx) for idx, _ in self._groups)

    def __len__(self) -> int:
        return len(self.controllers)

    def __getitem__(self, j: int) -> Any:
        return self.controllers[j]

    def reset(self) -> None:
        """Reset every controller and every group's warm starts (call between runs)."""
        for j in self._alone:
            self.controllers[j].reset()
        for _, group in self._groups:
            group.reset()

    def step_batch(self, t: float, X: np.ndarray, ref: Any) -> tuple[np.ndarray, list[dict[str, Any]]]:
        """The thrust ``(R, 4)`` of every run at time ``t`` for the states ``X`` ``(R, 6)``, and one info per run."""
        F = np.empty((len(self.controllers), 4))
        infos: list[dict[str, Any]] = [{} for _ in self.controllers]
        windows: dict[tuple[int, float], np.ndarray] = {}  # one reference window per horizon and step
        for idx, group in self._groups:
            key = group.window
            if key not in windows:
                windows[key] = reference_window(ref, float(t), *key)
            F[idx], group_infos = group.step_batch(t, X[idx], ref, windows[key])
            for j, info in zip(idx.tolist(), group_infos):
                infos[j] = info
        for j in self._alone:
            f, infos[j] = self.controllers[j].step(t, X[j].copy(), ref)
            F[j] = np.asarray(f, dtype=float)
        return F, infos

    def finish(self) -> None:
        """Hand the groups' counters and plans to the runs' own controllers (after the last step)."""
        for _, group in self._groups:
            group.sync()
