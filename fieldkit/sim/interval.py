"""A control interval of every run's plant and water in one compiled call.

The closed loop (:mod:`fieldkit.sim.loop`) holds the thrust over a control
period of ``substeps`` plant steps. With a seeded
:class:`~fieldkit.sim.disturbances.DisturbanceProcess` as the water, this
module advances the whole interval of all runs in C: per plant step and run,
the process's forces and current (waves' second-order filter and drift
clamp, wind, Gauss–Markov current, Euler–Maruyama with the noise scaled by
√dt), the simulated IMU sample when one is due, the RK4 step (casadi's
generated :func:`~fieldkit.model.dynamics.casadi_plant_step`, in the same
library) and the disturbance table's mean over the interval. The C loops
over the runs, so one library serves every batch size.

The numbers are the numpy path's (:class:`NumpyInterval`,
the reference): each run's noise comes from its own seeded generator, taken
in the order the numpy path draws it (:meth:`DisturbanceProcess.take_noise`),
and the C evaluates the same expressions in the same order, compiled
without contraction of multiply-adds; what differs is the last bit of
``cos``/``sin``/``atan2`` (libm against numpy's), so the tables agree to
rounding (1e-9 in the tests).
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

import numpy as np

from fieldkit.errors import ConfigError, SimulationError
from fieldkit.sim.disturbances import DisturbanceProcess
from fieldkit.sim.interval_source import SOURCE

__all__ = ["CompiledInterval", "TableInterval", "NumpyInterval", "make_interval", "interval_library", "diverged_message"]

#: The flags of the library: the code cache's, without contracting a*b+c into an FMA (numpy does not).
_FLAGS = (("-O3", "-march=native", "-ffp-contract=off", "-fPIC", "-shared"),
          ("-O3", "-ffp-contract=off", "-fPIC", "-shared"))


def interval_library(directory: Path | None = None) -> Path:
    """The compiled library (casadi's plant step and the interval loop; cached on disk, one for any batch size).

    Raises :class:`~fieldkit.errors.CompileError` without a working C compiler.
    """
    from fieldkit.compile.codecache import compile_function
    from fieldkit.model.dynamics import casadi_plant_step

    fn = casadi_plant_step()
    return compile_function(fn, directory, _FLAGS, extra_source=SOURCE.replace("FK_STEP", fn.name()))


def diverged_message(t: float, run: int, runs: int, x: np.ndarray, fd: np.ndarray) -> str:
    """The error of a plant step that made run ``run``'s state non-finite."""
    return (f"simulation diverged at t={t:.2f} s{f' in run {run}' if runs > 1 else ''}: the vessel state became "
            f"non-finite after a step from x={[round(v, 4) for v in x.tolist()]}, f={fd.tolist()}")


class _CInterval:
    """What the compiled intervals share: the library entry, the loop's buffers and their check, the call
    with its leading arguments (runs, plant steps, times, IMU and disturbance-table rows) and the error of a
    run whose state became non-finite. A subclass sets ``_ptrs``, the entry's pointer arguments."""

    def __init__(self, entry: str, extra_ints: int, pointers: int, vec: np.ndarray, dt_plant: float,
                 substeps: int, x: np.ndarray, dist_rows: np.ndarray, imu: np.ndarray | None,
                 imu_every: int | None) -> None:
        self._entry = getattr(ctypes.CDLL(str(interval_library())), entry)
        self._entry.restype = ctypes.c_int
        argtypes: list[Any] = [ctypes.c_int, ctypes.c_int, ctypes.c_double, ctypes.c_double]
        self._entry.argtypes = argtypes + [ctypes.c_int] * (5 + extra_ints) + [ctypes.c_void_p] * pointers
        R = vec.shape[0]
        self._P = np.ascontiguousarray(vec, dtype=float)
        self._F = np.zeros((R, 4))
        self._bad = ctypes.c_int(0)
        self.x, self.dist_rows, self.imu, self.substeps, self.dt = x, dist_rows, imu, substeps, dt_plant
        for a in (x, dist_rows) + (() if imu is None else (imu,)):
            if not a.flags.c_contiguous or a.dtype != np.float64:
                raise ValueError("internal: the loop's buffers must be C-contiguous float arrays")
        self._every = imu_every or 0
        self._per = 0 if imu is None else len(range(0, substeps, self._every))
        self._ptrs: tuple[int, ...] = ()

    def _run(self, k: int, t: float, fd: np.ndarray, *extra: int) -> None:
        """Control interval ``k`` from ``t`` in C under the thrust ``fd``; a SimulationError on divergence."""
        self._F[:] = fd
        R, dt = self.x.shape[0], self.dt
        stride = 0 if self.imu is None else self.imu.shape[1]
        step = self._entry(R, self.substeps, dt, t, self._every if self.imu is not None else 0, stride,
                           k * self._per, self.dist_rows.shape[1], k, *extra, *self._ptrs)
        if step >= 0:
            j = self._bad.value
            raise SimulationError(diverged_message(t + step * dt, j, R, self.x[j], self._F[j]))


class CompiledInterval(_CInterval):
    """The plants and the :class:`DisturbanceProcess` of ``R`` runs, advanced a control interval per call.

    Args:
        process: The runs' water (one run or a batch); its state is taken on and handed back by :meth:`finish`.
        vec: Parameter vectors ``(R, 9)``.
        x: The runs' states ``(R, 6)``, advanced in place.
        dist_rows: The disturbance table ``(R, n, 5)``; :meth:`advance` writes row ``k``.
        imu: The IMU table ``(R, n * per_interval, 4)`` or None; ``imu_every``: plant steps between samples.
    """

    def __init__(self, process: DisturbanceProcess, vec: np.ndarray, dt_plant: float, substeps: int,
                 x: np.ndarray, dist_rows: np.ndarray, imu: np.ndarray | None, imu_every: int | None) -> None:
        super().__init__("vessel_plant_step_interval", 0, 9, vec, dt_plant, substeps, x, dist_rows, imu, imu_every)
        self.process = process
        cfg, state = process.packed()
        self._cfg, self._S = cfg, state
        self._noise = np.zeros((vec.shape[0], substeps, 5))
        self._ptrs = (cfg.ctypes.data, self._P.ctypes.data, self._F.ctypes.data, x.ctypes.data, state.ctypes.data,
                      self._noise.ctypes.data, dist_rows.ctypes.data, 0 if imu is None else imu.ctypes.data,
                      ctypes.addressof(self._bad))

    def advance(self, k: int, t: float, fd: np.ndarray) -> None:
        """Hold the delivered thrust ``fd`` (R, 4) over control interval ``k`` (starting at ``t``) for every run.

        Raises :class:`~fieldkit.errors.SimulationError` when a state became non-finite (the process's state
        is then that of the failed step).
        """
        self._noise[:] = self.process.take_noise(self.substeps)
        self._run(k, t, fd)

    def finish(self) -> None:
        """Hand the process's state back to the :class:`DisturbanceProcess`."""
        self.process.unpack(self._S)


class TableInterval(_CInterval):
    """The plants of ``R`` runs in a :class:`~fieldkit.sim.water.TableDisturbance` (a force table in the
    inertial frame and an optional current table, e.g. a replay's reconstructed water), advanced a control
    interval per call in C (``FK_STEP_table``): the numpy path's expressions, in its order.

    Arguments as :class:`CompiledInterval`'s, with the source ``dist``; the source's tables are read, not
    stepped (it keeps no state).
    """

    def __init__(self, dist: Any, vec: np.ndarray, dt_plant: float, substeps: int, x: np.ndarray,
                 dist_rows: np.ndarray, imu: np.ndarray | None, imu_every: int | None) -> None:
        super().__init__("vessel_plant_step_table", 2, 8, vec, dt_plant, substeps, x, dist_rows, imu, imu_every)
        R = vec.shape[0]
        grid = dist.forces_grid()
        self._grid = np.ascontiguousarray(grid if grid.ndim == 3 else grid[None], dtype=float)
        cur = dist.current_grid()
        self._cur = None if cur is None else np.ascontiguousarray(cur if cur.ndim == 3 else cur[None], dtype=float)
        if self._grid.shape[0] != R or (self._cur is not None and self._cur.shape[0] != R):
            raise ValueError(f"internal: a table of {self._grid.shape[0]} run(s) for {R} plant(s)")
        self._ptrs = (self._P.ctypes.data, self._F.ctypes.data, x.ctypes.data, self._grid.ctypes.data,
                      0 if self._cur is None else self._cur.ctypes.data, dist_rows.ctypes.data,
                      0 if imu is None else imu.ctypes.data, ctypes.addressof(self._bad))

    def advance(self, k: int, t: float, fd: np.ndarray) -> None:
        """As :meth:`CompiledInterval.advance`."""
        steps = self._grid.shape[2]
        if (k + 1) * self.substeps > steps:
            raise SimulationError(f"the disturbance table covers {steps} plant steps; control interval {k} needs "
                                  f"{(k + 1) * self.substeps}")
        self._run(k, t, fd, steps, k * self.substeps)

    def finish(self) -> None:
        """Nothing to hand back: the tables are the source's."""


def try_compiled_interval(dist: Any, vec: np.ndarray, dt_plant: float, substeps: int, x: np.ndarray,
                          dist_rows: np.ndarray, imu: np.ndarray | None, imu_every: int | None
                          ) -> CompiledInterval | TableInterval | None:
    """A :class:`CompiledInterval` for a generated disturbance source, a :class:`TableInterval` for a
    :class:`~fieldkit.sim.water.TableDisturbance`, or None (another source, or no compiler)."""
    from fieldkit.errors import CompileError
    from fieldkit.sim.water import TableDisturbance

    process = getattr(dist, "process", None)
    try:
        if isinstance(process, DisturbanceProcess):
            return CompiledInterval(process, vec, dt_plant, substeps, x, dist_rows, imu, imu_every)
        if isinstance(dist, TableDisturbance):
            return TableInterval(dist, vec, dt_plant, substeps, x, dist_rows, imu, imu_every)
    except (CompileError, OSError):
        return None
    return None


class _BatchModel:
    """RK4 step (and ODE, for the IMU) of ``R`` boats at once, each with its own parameters (the numpy path).

    One ctypes call per plant step for all runs (the C loop over the runs of
    :func:`interval_library`); without a compiler the casadi graph runs
    translated to numpy. The state lives in the loop's buffer ``x`` (one row
    per run), the delivered thrust is set once per control period.
    """

    def __init__(self, vec: np.ndarray, dt_plant: float, x: np.ndarray) -> None:
        from fieldkit.errors import CompileError
        from fieldkit.model.dynamics import python_model_functions

        R = vec.shape[0]
        self._p = np.ascontiguousarray(vec, dtype=float)
        self.x, self._f = x, np.zeros((R, 4))
        self._nu, self._tau = np.zeros((R, 3)), np.zeros((R, 3))
        self._out, self.xdot = np.zeros((R, 6)), np.zeros((R, 6))
        self._p_cols = tuple(self._p[:, i].copy() for i in range(9))
        self._h = (dt_plant,)
        self._call: Any = None
        try:
            entry = ctypes.CDLL(str(interval_library())).vessel_plant_step_batch
            entry.restype = ctypes.c_int
            argtypes: list[Any] = [ctypes.c_int, ctypes.c_double]
            entry.argtypes = argtypes + [ctypes.c_void_p] * 7
            ptrs = tuple(a.ctypes.data for a in (x, self._f, self._p, self._nu, self._tau, self._out, self.xdot))
            self._call = lambda: entry(R, dt_plant, *ptrs)
        except (CompileError, OSError):
            self._call = None
        self._ode_n, self._rk4_n = python_model_functions("numpy")

    def set_thrust(self, fd: np.ndarray) -> None:
        self._f[:] = fd

    def set_water(self, nu_c: tuple, tau: tuple, one: bool) -> None:
        """Body-frame current and force: three arrays of one entry per run, or (``one``) three floats."""
        if one:
            self._nu[0], self._tau[0] = nu_c, tau
        else:
            self._nu.T[:] = nu_c
            self._tau.T[:] = tau

    def _cols(self) -> tuple[Any, ...]:
        return self.x.T, self._f.T, self._p_cols, self._nu.T, self._tau.T

    def derivative(self) -> np.ndarray:
        """State derivatives ``(R, 6)`` at the current state, thrust and water (the buffer :attr:`xdot`)."""
        if self._call is None:
            self.xdot[:] = np.stack(np.broadcast_arrays(*self._ode_n(*self._cols())[0]), axis=1)
        else:
            self._call()
        return self.xdot

    def step(self) -> bool:
        """Advance :attr:`x` by one RK4 step; False (and :attr:`x` unchanged) when a state became non-finite."""
        if self._call is None:
            self._out[:] = np.stack(np.broadcast_arrays(*self._rk4_n(*self._cols(), self._h)[0]), axis=1)
        else:
            self._call()
        if not np.isfinite(self._out).all():
            return False
        self.x[:] = self._out
        return True

    def bad_run(self) -> int:
        """The first run whose next state is non-finite (after a failed :meth:`step`)."""
        return int(np.flatnonzero(~np.all(np.isfinite(self._out), axis=1))[0])


class NumpyInterval:
    """The reference: a control interval as ``substeps`` plant steps of the disturbance source on numpy
    arrays (floats for one run) and :class:`_BatchModel`; any source (a table too). Arguments as
    :class:`CompiledInterval`'s, with the source ``dist``."""

    def __init__(self, dist: Any, vec: np.ndarray, dt_plant: float, substeps: int, x: np.ndarray,
                 dist_rows: np.ndarray, imu: np.ndarray | None, imu_every: int | None) -> None:
        self.model = _BatchModel(vec, dt_plant, x)
        self.dist, self.dt, self.substeps = dist, dt_plant, substeps
        self.x, self.dist_rows, self.imu, self.every = x, dist_rows, imu, imu_every or 1
        self._scalar = not getattr(dist, "batch", False)
        self._zeros = np.zeros(vec.shape[0])
        self._n_imu = 0

    def advance(self, k: int, t: float, fd: np.ndarray) -> None:
        """As :meth:`CompiledInterval.advance`."""
        model, x, dist, imu, dt = self.model, self.x, self.dist, self.imu, self.dt
        model.set_thrust(fd)
        acc = [0.0] * 5
        for j in range(self.substeps):
            if self._scalar:
                _, _, psi, u, v, _ = x[0].tolist()
            else:
                psi, u, v = x[:, 2], x[:, 3], x[:, 4]
            nu_c, tau = dist.step(k * self.substeps + j, dt, psi, u, v)
            model.set_water(nu_c, tau, self._scalar)
            if imu is not None and j % self.every == 0:
                xdot = model.derivative()
                row = imu[:, self._n_imu]
                row[:, 0] = t + j * dt
                row[:, 1] = -x[:, 5]
                row[:, 2] = xdot[:, 3] - x[:, 5] * x[:, 4]
                row[:, 3] = xdot[:, 4] + x[:, 5] * x[:, 3]
                self._n_imu += 1
            if not model.step():
                bad = model.bad_run()
                raise SimulationError(diverged_message(t + j * dt, bad, x.shape[0], x[bad], fd[bad]))
            acc = [a + b for a, b in zip(acc, dist.record(tau))]
        self.dist_rows[:, k] = (np.stack(np.broadcast_arrays(*acc, self._zeros)[:5]) / self.substeps).T

    def finish(self) -> None:
        """Nothing to hand back: the source kept its own state."""


def make_interval(dist: Any, vec: np.ndarray, dt_plant: float, substeps: int, x: np.ndarray,
                  dist_rows: np.ndarray, imu: np.ndarray | None, imu_every: int | None,
                  plant_code: str = "auto") -> CompiledInterval | TableInterval | NumpyInterval:
    """The compiled interval for a generated or table disturbance (``plant_code="auto"``) when it compiles,
    else numpy."""
    if plant_code not in ("auto", "numpy"):
        raise ConfigError(f"plant code must be 'auto' or 'numpy', got {plant_code!r}")
    if plant_code == "auto":
        compiled = try_compiled_interval(dist, vec, dt_plant, substeps, x, dist_rows, imu, imu_every)
        if compiled is not None:
            return compiled
    return NumpyInterval(dist, vec, dt_plant, substeps, x, dist_rows, imu, imu_every)
