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

__all__ = ["CompiledInterval", "NumpyInterval", "make_interval", "interval_library", "diverged_message"]

#: The flags of the library: the code cache's, without contracting a*b+c into an FMA (numpy does not).
_FLAGS = (("-O3", "-march=native", "-ffp-contract=off", "-fPIC", "-shared"),
          ("-O3", "-ffp-contract=off", "-fPIC", "-shared"))

_SOURCE = r"""
static void fk_wind(const double* c, double s, double psi, double u, double v, double* tau) {
  double rel = c[10] - psi;
  double u_rw = u - c[9] * cos(rel), v_rw = v - c[9] * sin(rel);
  double vrw2 = u_rw * u_rw + v_rw * v_rw;
  double gamma = -atan2(v_rw, u_rw);
  double cdl = fabs(gamma) <= 1.5707963267948966 ? c[15] : c[16];
  double cdl_lateral = cdl * c[12] / c[13];
  double s2 = sin(2.0 * gamma);
  double den = 1.0 - 0.5 * c[18] * (1.0 - cdl_lateral / c[17]) * (s2 * s2);
  double cx = -cdl * cos(gamma) / den, cy = c[17] * sin(gamma) / den;
  double cn = -0.18 * (gamma - copysign(1.5707963267948966, gamma)) * cy;
  double q = 0.5 * c[11] * vrw2;
  tau[0] = tau[0] + s * (q * cx * c[12]);
  tau[1] = tau[1] + s * (q * cy * c[13]);
  tau[2] = tau[2] + s * (q * cn * c[13] * c[14]);
}

static double fk_clip(double x, double lo, double hi) { x = x < lo ? lo : x; return x > hi ? hi : x; }

/* The water of one run and plant step: current nu and force tau at the state, then the process advanced. */
static void fk_water(const double* c, int flags, double dt, double sq, const double* x, double* S,
                     const double* xi, double* nu, double* tau) {
  double psi = x[2], u = x[3], v = x[4], s = S[7];
  nu[0] = nu[1] = nu[2] = 0.0; tau[0] = tau[1] = tau[2] = 0.0;
  if (flags & 4) { double rel = c[23] - psi; nu[0] = S[6] * cos(rel); nu[1] = S[6] * sin(rel); }
  if (flags & 1) {
    double F = S[1] + S[4], Nw = S[3] + S[5], rel = c[8] - psi;
    tau[0] = 0.0 + F * cos(rel); tau[1] = 0.0 + F * sin(rel); tau[2] = 0.0 + Nw;
  }
  if (flags & 2) fk_wind(c, s, psi, u, v, tau);
  if (flags & 1) {
    double speed = hypot(u, v), hot = psi + atan2(v, u);
    double oe = fk_clip(fabs(c[0] - c[25] * speed * cos(c[8] - hot)), 1e-3, INFINITY);
    int k;
    for (k = 0; k < 2; ++k) {
      double* st = S + 2 * k;
      double sigma = k == 0 ? c[3] : c[4];
      double xdd = -(oe * oe) * st[0] - 2.0 * c[1] * oe * st[1];
      double x0 = st[0];
      st[0] = x0 + dt * st[1];
      st[1] = st[1] + dt * xdd + s * c[2] * sigma * sq * xi[k];
    }
    for (k = 0; k < 2; ++k) {
      double scale_k = k == 0 ? 1.0 : c[26];
      double dmax = s * (k == 0 ? c[6] : c[7]);
      S[4 + k] = fk_clip(S[4 + k] + s * c[5] * scale_k * sq * xi[2 + k], -dmax, dmax);
    }
  }
  if (flags & 4) {
    double vc = S[6] + dt * (-c[19] * (S[6] - s * c[20])) + s * c[21] * sq * xi[4];
    S[6] = fk_clip(vc, 0.0, s * c[22]);
  }
}

/* One plant step of R runs (the numpy path's plant): out and xdot (R, 6) from x, f, p, nu, tau. */
CASADI_SYMBOL_EXPORT int FK_STEP_batch(int R, double h, const double* X, const double* Fd, const double* P,
    const double* NU, const double* TAU, double* OUT, double* XDOT) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  int j;
  FK_STEP_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  {
    const casadi_real* arg[sz_arg > 6 ? sz_arg : 6];
    casadi_real* res[sz_res > 2 ? sz_res : 2];
    casadi_int iw[sz_iw > 1 ? sz_iw : 1];
    casadi_real w[sz_w > 1 ? sz_w : 1];
    for (j = 0; j < R; ++j) {
      arg[0] = X + 6 * j; arg[1] = Fd + 4 * j; arg[2] = P + 9 * j; arg[3] = NU + 3 * j; arg[4] = TAU + 3 * j;
      arg[5] = &h; res[0] = OUT + 6 * j; res[1] = XDOT + 6 * j;
      FK_STEP(arg, res, iw, w, 0);
    }
  }
  return 0;
}

/* One control interval of R runs: returns -1, or the plant step that made run *bad's state non-finite. */
CASADI_SYMBOL_EXPORT int FK_STEP_interval(int R, int substeps, double dt, double t0, int imu_every,
    int imu_stride, int imu_row0, int dist_stride, int dist_row, const double* c, const double* P,
    const double* Fd, double* X, double* S, const double* noise, double* dist, double* imu, int* bad) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  int i, j, m, flags = (int)c[24];
  double sq = sqrt(dt), h = dt, cd = cos(c[23]), sd = sin(c[23]);
  FK_STEP_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  for (j = 0; j < R; ++j) for (m = 0; m < 5; ++m) dist[(j * dist_stride + dist_row) * 5 + m] = 0.0;
  {
    const casadi_real* arg[sz_arg > 6 ? sz_arg : 6];
    casadi_real* res[sz_res > 2 ? sz_res : 2];
    casadi_int iw[sz_iw > 1 ? sz_iw : 1];
    casadi_real w[sz_w > 1 ? sz_w : 1];
    double nu[3], tau[3], out[6], xdot[6];
    for (i = 0; i < substeps; ++i) {
      for (j = 0; j < R; ++j) {
        double* x = X + 6 * j;
        double* row = dist + (j * dist_stride + dist_row) * 5;
        fk_water(c, flags, dt, sq, x, S + 8 * j, noise + (j * substeps + i) * 5, nu, tau);
        arg[0] = x; arg[1] = Fd + 4 * j; arg[2] = P + 9 * j; arg[3] = nu; arg[4] = tau; arg[5] = &h;
        res[0] = out; res[1] = xdot;
        FK_STEP(arg, res, iw, w, 0);
        if (imu_every > 0 && i % imu_every == 0) {
          double* r = imu + (j * imu_stride + imu_row0 + i / imu_every) * 4;
          r[0] = t0 + i * dt; r[1] = -x[5]; r[2] = xdot[3] - x[5] * x[4]; r[3] = xdot[4] + x[5] * x[3];
        }
        for (m = 0; m < 6; ++m) if (!isfinite(out[m])) { *bad = j; return i; }
        for (m = 0; m < 6; ++m) x[m] = out[m];
        row[0] = row[0] + tau[0]; row[1] = row[1] + tau[1]; row[2] = row[2] + tau[2];
        if (flags & 4) { row[3] = row[3] + S[8 * j + 6] * cd; row[4] = row[4] + S[8 * j + 6] * sd; }
        else { row[3] = row[3] + 0.0; row[4] = row[4] + 0.0; }
      }
    }
  }
  for (j = 0; j < R; ++j) for (m = 0; m < 5; ++m) dist[(j * dist_stride + dist_row) * 5 + m] /= substeps;
  return -1;
}
"""


def interval_library(directory: Path | None = None) -> Path:
    """The compiled library (casadi's plant step and the interval loop; cached on disk, one for any batch size).

    Raises :class:`~fieldkit.errors.CompileError` without a working C compiler.
    """
    from fieldkit.compile.codecache import compile_function
    from fieldkit.model.dynamics import casadi_plant_step

    fn = casadi_plant_step()
    return compile_function(fn, directory, _FLAGS, extra_source=_SOURCE.replace("FK_STEP", fn.name()))


def diverged_message(t: float, run: int, runs: int, x: np.ndarray, fd: np.ndarray) -> str:
    """The error of a plant step that made run ``run``'s state non-finite."""
    return (f"simulation diverged at t={t:.2f} s{f' in run {run}' if runs > 1 else ''}: the vessel state became "
            f"non-finite after a step from x={[round(v, 4) for v in x.tolist()]}, f={fd.tolist()}")


class CompiledInterval:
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
        lib = ctypes.CDLL(str(interval_library()))
        self._entry = lib.vessel_plant_step_interval
        self._entry.restype = ctypes.c_int
        argtypes: list[Any] = [ctypes.c_int, ctypes.c_int, ctypes.c_double, ctypes.c_double]
        self._entry.argtypes = argtypes + [ctypes.c_int] * 5 + [ctypes.c_void_p] * 9
        self.process, self.substeps, self.dt = process, substeps, dt_plant
        cfg, state = process.packed()
        R = vec.shape[0]
        self._cfg, self._S = cfg, state
        self._P = np.ascontiguousarray(vec, dtype=float)
        self._F = np.zeros((R, 4))
        self._noise = np.zeros((R, substeps, 5))
        self._bad = ctypes.c_int(0)
        self.x, self.dist_rows, self.imu = x, dist_rows, imu
        for a in (x, dist_rows) + (() if imu is None else (imu,)):
            if not a.flags.c_contiguous or a.dtype != np.float64:
                raise ValueError("internal: the loop's buffers must be C-contiguous float arrays")
        self._every = imu_every or 0
        self._per = 0 if imu is None else len(range(0, substeps, self._every))
        self._ptrs = (cfg.ctypes.data, self._P.ctypes.data, self._F.ctypes.data, x.ctypes.data, state.ctypes.data,
                      self._noise.ctypes.data, dist_rows.ctypes.data, 0 if imu is None else imu.ctypes.data,
                      ctypes.addressof(self._bad))
        self._dims = (R, substeps, dt_plant)

    def advance(self, k: int, t: float, fd: np.ndarray) -> None:
        """Hold the delivered thrust ``fd`` (R, 4) over control interval ``k`` (starting at ``t``) for every run.

        Raises :class:`~fieldkit.errors.SimulationError` when a state became non-finite (the process's state
        is then that of the failed step).
        """
        self._F[:] = fd
        self._noise[:] = self.process.take_noise(self.substeps)
        R, substeps, dt = self._dims
        n = self.dist_rows.shape[1]
        stride = 0 if self.imu is None else self.imu.shape[1]
        step = self._entry(R, substeps, dt, t, self._every if self.imu is not None else 0, stride, k * self._per, n, k,
                           *self._ptrs)
        if step >= 0:
            j = self._bad.value
            raise SimulationError(diverged_message(t + step * dt, j, R, self.x[j], self._F[j]))

    def finish(self) -> None:
        """Hand the process's state back to the :class:`DisturbanceProcess`."""
        self.process.unpack(self._S)


def try_compiled_interval(dist: Any, vec: np.ndarray, dt_plant: float, substeps: int, x: np.ndarray,
                          dist_rows: np.ndarray, imu: np.ndarray | None, imu_every: int | None
                          ) -> CompiledInterval | None:
    """A :class:`CompiledInterval` for a generated disturbance source, or None (a table, or no compiler)."""
    from fieldkit.errors import CompileError

    process = getattr(dist, "process", None)
    if not isinstance(process, DisturbanceProcess):
        return None
    try:
        return CompiledInterval(process, vec, dt_plant, substeps, x, dist_rows, imu, imu_every)
    except (CompileError, OSError):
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
                  plant_code: str = "auto") -> CompiledInterval | NumpyInterval:
    """The compiled interval for a generated disturbance (``plant_code="auto"``) when it compiles, else numpy."""
    if plant_code not in ("auto", "numpy"):
        raise ConfigError(f"plant code must be 'auto' or 'numpy', got {plant_code!r}")
    if plant_code == "auto":
        compiled = try_compiled_interval(dist, vec, dt_plant, substeps, x, dist_rows, imu, imu_every)
        if compiled is not None:
            return compiled
    return NumpyInterval(dist, vec, dt_plant, substeps, x, dist_rows, imu, imu_every)
