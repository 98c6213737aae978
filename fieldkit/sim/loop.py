"""The one closed-loop core: a plant, a disturbance source, a controller per run, one recording builder.

:func:`simulate`, :func:`simulate_many`, :mod:`fieldkit.sim.batch` and the
counterfactual replay all run :func:`run_closed_loop`:

- a :class:`Plant` per run: the model of DESIGN §3 with its parameters and
  the thrusters' gains (delivered force = gain x commanded, the commanded
  force saturated to ±f_max first, as a driver would);
- a disturbance source (:mod:`fieldkit.sim.water`): :class:`GeneratedDisturbance` (a seeded
  :class:`~fieldkit.sim.disturbances.DisturbanceProcess`, one run or many)
  or :class:`TableDisturbance` (a force table in the inertial frame, e.g. the
  disturbance reconstructed from a log, interpolated in time and turned into
  the body frame of the *simulated* heading);
- the controllers (``step(t, x, ref) -> (f, info)``, one per run), or a
  :class:`~fieldkit.control.batch.ControllerBatch` of them
  (``step_batch(t, X, ref) -> (F, infos)``: the runs' controllers in one
  compiled call per step), or a table of held commands;
- :func:`build_recording` turns the arrays of one run into a :class:`Recording`.

One loop for every case: all plants advance in lockstep (the one casadi
model mapped over the runs and compiled, or translated to numpy), one run
being a batch of one; each run draws its own seeded noise, so run ``j`` of a
batch equals the single run to rounding.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import pandas as pd

from fieldkit.errors import ConfigError, SimulationError
from fieldkit.model.dynamics import python_model_functions
from fieldkit.model.params import VesselParams
from fieldkit.recording.recording import STATE_COLUMNS, THRUST_COLUMNS, Recording
from fieldkit.sim.water import DisturbanceSource, GeneratedDisturbance, TableDisturbance

__all__ = ["Plant", "DisturbanceSource", "GeneratedDisturbance", "TableDisturbance", "HeldThrust",
           "LoopTrace", "run_closed_loop", "build_recording", "DISTURBANCE_COLUMNS"]

#: Columns of the disturbance table of a run: body-frame force and moment, inertial current velocity.
DISTURBANCE_COLUMNS: tuple[str, ...] = ("X", "Y", "N", "uc", "vc")


@dataclass(frozen=True)
class Plant:
    """The simulated boat.

    Attributes:
        params: Vessel parameters of the model.
        thrust_gains: Delivered/commanded force of f1..f4 (1 = the thruster delivers what is commanded).
    """

    params: VesselParams = VesselParams()
    thrust_gains: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        gains = tuple(float(g) for g in self.thrust_gains)
        if len(gains) != 4 or not all(math.isfinite(g) and g > 0 for g in gains):
            raise ConfigError(f"thrust gains must be four finite positive numbers, got {list(self.thrust_gains)}")
        object.__setattr__(self, "thrust_gains", gains)


class HeldThrust:
    """Commands of every run given in advance, shape ``(runs, n, 4)``, held over each control period."""

    name = "held"

    def __init__(self, thrust: np.ndarray) -> None:
        self.thrust = np.asarray(thrust, float)


@dataclass(frozen=True)
class LoopTrace:
    """The arrays of one run, as the loop produced them (control-rate rows, IMU at its own rate)."""

    states: np.ndarray
    thrusts: np.ndarray
    disturbance: np.ndarray
    infos: tuple[dict[str, Any], ...]
    imu: np.ndarray | None


_INFO_KEYS = ("solve_ms", "status", "relaxed")


class _BatchModel:
    """RK4 step (and ODE, for the IMU) of ``R`` boats at once, each with its own parameters.

    The casadi model mapped over the runs and compiled to C (cached on disk
    by :mod:`fieldkit.compile.codecache`) costs one ctypes call per step for
    all runs; without a compiler the same graph runs translated to numpy.
    The state lives in the buffer :attr:`x` (one row per run), the delivered
    thrust is set once per control period (:meth:`set_thrust`), so a plant
    step copies nothing but the disturbance in.
    """

    def __init__(self, vec: np.ndarray, dt_plant: float, imu: bool) -> None:
        R = vec.shape[0]
        self._p = np.ascontiguousarray(vec, dtype=float)
        self.x, self._f = np.zeros((R, 6)), np.zeros((R, 4))
        self._nu, self._tau = np.zeros((R, 3)), np.zeros((R, 3))
        self._out, self.xdot = np.zeros((R, 6)), np.zeros((R, 6))
        self._p_cols = tuple(self._p[:, i].copy() for i in range(9))
        self._h = (dt_plant,)
        self._rk4_c = self._ode_c = None
        try:
            from fieldkit.compile.codecache import CompiledFunction, compile_function
            from fieldkit.errors import CompileError
            from fieldkit.model.dynamics import casadi_ode, casadi_rk4

            try:
                rk4 = casadi_rk4().map(R)
                h = np.full((R, 1), dt_plant)
                self._hbuf = h
                self._rk4_c = CompiledFunction(rk4, compile_function(rk4),
                                               [self.x, self._f, self._p, self._nu, self._tau, h], [self._out])
                if imu:
                    ode = casadi_ode().map(R)
                    self._ode_c = CompiledFunction(ode, compile_function(ode),
                                                   [self.x, self._f, self._p, self._nu, self._tau], [self.xdot])
            except (CompileError, OSError):
                self._rk4_c = self._ode_c = None
        except ImportError:  # pragma: no cover - casadi is a dependency
            pass
        self._ode_n, self._rk4_n = python_model_functions("numpy")

    def set_thrust(self, fd: np.ndarray) -> None:
        """The delivered thrust ``(R, 4)`` held over the next plant steps."""
        self._f[:] = fd

    def set_water(self, nu_c: tuple, tau: tuple) -> None:
        """Body-frame current and force (three arrays of one entry per run) for the next plant step."""
        self._nu.T[:] = nu_c
        self._tau.T[:] = tau

    def set_water_one(self, nu_c: tuple, tau: tuple) -> None:
        """:meth:`set_water` for one run: three floats each."""
        self._nu[0] = nu_c
        self._tau[0] = tau

    def _cols(self) -> tuple[Any, ...]:
        return self.x.T, self._f.T, self._p_cols, self._nu.T, self._tau.T

    def derivative(self) -> np.ndarray:
        """State derivatives ``(R, 6)`` at the current state, thrust and water (the buffer :attr:`xdot`)."""
        if self._ode_c is None:
            self.xdot[:] = np.stack(np.broadcast_arrays(*self._ode_n(*self._cols())[0]), axis=1)
        else:
            self._ode_c()
        return self.xdot

    def step(self) -> bool:
        """Advance :attr:`x` by one RK4 step; False (and :attr:`x` unchanged) when a state became non-finite."""
        if self._rk4_c is None:
            self._out[:] = np.stack(np.broadcast_arrays(*self._rk4_n(*self._cols(), self._h)[0]), axis=1)
        else:
            self._rk4_c()
        if not math.isfinite(self._out.sum()):
            return False
        self.x[:] = self._out
        return True

    def bad_run(self) -> int:
        """The first run whose next state is non-finite (after a failed :meth:`step`)."""
        return int(np.flatnonzero(~np.all(np.isfinite(self._out), axis=1))[0])


def _info_row(info: dict[str, Any]) -> dict[str, Any]:
    row = {"solve_ms": info.get("solve_ms", np.nan), "status": str(info.get("status", "ok"))}
    if "relaxed" in info:
        row["relaxed"] = bool(info["relaxed"])
    return row


def run_closed_loop(plants: Sequence[Plant], controllers: Sequence[Any] | HeldThrust,
                    disturbance: DisturbanceSource, reference: Any, x0: np.ndarray, n_steps: int, *,
                    dt_plant: float = 0.01, dt_control: float = 0.1, imu_rate_hz: float | None = 50.0,
                    progress: Callable[[float], None] | None = None) -> list[LoopTrace]:
    """Run ``len(plants)`` closed loops for ``n_steps`` control periods and return their traces.

    Args:
        plants: One :class:`Plant` per run.
        controllers: One controller per run (each is ``reset`` first), or a
            :class:`~fieldkit.control.batch.ControllerBatch` of them (stepped together by its
            ``step_batch``), or a :class:`HeldThrust`.
        disturbance: The disturbance source (batch mode when there are several runs).
        reference: The reference object handed to the controllers.
        x0: Initial state ``(6,)`` or one per run ``(runs, 6)``.
        n_steps: Control periods to simulate.
        dt_plant, dt_control: Plant step and control period [s] (a whole multiple of it).
        imu_rate_hz: Rate of the simulated IMU table, or ``None`` for none.
        progress: Called with the fraction done.
    """
    ratio = dt_control / dt_plant
    if dt_plant <= 0 or abs(ratio - round(ratio)) > 1e-9:
        raise SimulationError("the control period must be a whole multiple of the plant step")
    runs = len(plants)
    if isinstance(controllers, HeldThrust):
        if controllers.thrust.shape[:2] != (runs, n_steps):
            raise SimulationError(f"held thrust has shape {controllers.thrust.shape}, expected ({runs}, {n_steps}, 4)")
    else:
        if len(controllers) != runs:
            raise SimulationError(f"got {len(controllers)} controllers for {runs} plants")
        if hasattr(controllers, "step_batch"):  # a ControllerBatch resets its runs and its groups
            cast(Any, controllers).reset()
        else:
            for c in controllers:
                c.reset()
    x0 = np.asarray(x0, float)
    x0 = np.tile(x0, (runs, 1)) if x0.ndim == 1 else x0
    if x0.shape != (runs, 6):
        raise SimulationError(f"initial state must have shape (6,) or ({runs}, 6), got {x0.shape}")
    if runs > 1 and not getattr(disturbance, "batch", False):
        raise SimulationError("several runs need a disturbance source in batch mode (one entry per run)")
    imu_every = None if imu_rate_hz is None else max(1, int(round(1.0 / (imu_rate_hz * dt_plant))))
    args = (plants, controllers, disturbance, reference, x0, n_steps, int(round(ratio)), dt_plant, dt_control,
            imu_every, progress)
    traces = _loop(*args)
    if hasattr(controllers, "finish"):
        controllers.finish()
    if progress is not None:
        progress(1.0)
    return traces


def _loop(plants: Sequence[Plant], controllers: Any, dist: Any, reference: Any, x0: np.ndarray, n: int,
          substeps: int, dt_plant: float, dt_control: float, imu_every: int | None,
          progress: Callable[[float], None] | None) -> list[LoopTrace]:
    """All runs in lockstep on arrays of one entry per run; one run is a batch of one.

    A disturbance source in batch mode gets arrays of one entry per run; a scalar
    one (one run) gets that run's floats.
    """
    R = len(plants)
    vec = np.array([pl.params.to_vector() for pl in plants])
    model = _BatchModel(vec, dt_plant, imu_every is not None)
    fmax = vec[:, 8][:, None]
    gains = np.array([pl.thrust_gains for pl in plants])  # (R, 4)
    held = isinstance(controllers, HeldThrust)
    batch = not held and hasattr(controllers, "step_batch")
    scalar = not getattr(dist, "batch", False)
    zeros = np.zeros(R)
    model.x[:] = x0
    x = model.x  # (R, 6), advanced in place
    states, thrusts, dist_rows = np.zeros((R, n, 6)), np.zeros((R, n, 4)), np.zeros((R, n, 5))
    infos: list[list[dict]] = [[] for _ in range(R)]
    every = imu_every or 1
    imu = None if imu_every is None else np.zeros((R, n * len(range(0, substeps, every)), 4))  # t, -r, ax, ay
    n_imu = 0
    for k in range(n):
        t = k * dt_control
        states[:, k] = x
        if held:
            F = controllers.thrust[:, k]
            rows = [{"solve_ms": 0.0, "status": "ok"}] * R
        elif batch:
            F, batch_infos = controllers.step_batch(t, x.copy(), reference)
            rows = [_info_row(info) for info in batch_infos]
        else:
            steps = [c.step(t, x[j].copy(), reference) for j, c in enumerate(controllers)]
            F = np.array([np.asarray(f, dtype=float) for f, _ in steps])
            rows = [_info_row(info) for _, info in steps]
        F = np.clip(F, -fmax, fmax)
        if not np.all(np.isfinite(F)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(F), axis=1))[0])
            name = "held" if held else getattr(controllers[bad], "name", "?")
            raise SimulationError(f"controller {name!r}{f' of run {bad}' if R > 1 else ''} returned non-finite "
                                  f"thrust at t={t:.2f} s")
        thrusts[:, k] = F
        for j in range(R):
            infos[j].append(rows[j])
        model.set_thrust(F * gains)
        acc = [0.0] * 5
        for j in range(substeps):
            if scalar:
                _, _, psi, u, v, _ = x[0].tolist()
            else:
                psi, u, v = x[:, 2], x[:, 3], x[:, 4]
            nu_c, tau = dist.step(k * substeps + j, dt_plant, psi, u, v)
            if scalar:
                model.set_water_one(nu_c, tau)
            else:
                model.set_water(nu_c, tau)
            if imu is not None and j % every == 0:
                xdot = model.derivative()
                row = imu[:, n_imu]
                row[:, 0] = t + j * dt_plant
                row[:, 1] = -x[:, 5]
                row[:, 2] = xdot[:, 3] - x[:, 5] * x[:, 4]
                row[:, 3] = xdot[:, 4] + x[:, 5] * x[:, 3]
                n_imu += 1
            if not model.step():
                bad = model.bad_run()
                raise SimulationError(
                    f"simulation diverged at t={t + j * dt_plant:.2f} s{f' in run {bad}' if R > 1 else ''}: the "
                    f"vessel state became non-finite after a step from x={[round(v, 4) for v in x[bad].tolist()]},"
                    f" f={(F[bad] * gains[bad]).tolist()}")
            acc = [a + b for a, b in zip(acc, dist.record(tau))]
        dist_rows[:, k] = (np.stack(np.broadcast_arrays(*acc, zeros)[:5]) / substeps).T
        x[:, 2] = (x[:, 2] + np.pi) % (2.0 * np.pi) - np.pi
        if progress is not None and k % 50 == 0:
            progress(k / n)
    return [LoopTrace(states[j], thrusts[j], dist_rows[j], tuple(infos[j]), None if imu is None else imu[j])
            for j in range(R)]


def build_recording(trace: LoopTrace, dt_control: float, meta: dict[str, Any], reference: Any = None,
                    controller_table: bool = True) -> Recording:
    """The :class:`Recording` of one run: state, thrust (commanded, saturated), disturbance, and when
    available reference (sampled at the control instants), imu and controller tables."""
    n = trace.states.shape[0]
    t_s = pd.Index(np.arange(n) * dt_control, name="t_s")
    tables = {"state": pd.DataFrame(trace.states, index=t_s, columns=list(STATE_COLUMNS)),
              "thrust": pd.DataFrame(trace.thrusts, index=t_s, columns=list(THRUST_COLUMNS))}
    if reference is not None:
        tables["reference"] = pd.DataFrame(reference.state(t_s.to_numpy()), index=t_s, columns=list(STATE_COLUMNS))
    tables["disturbance"] = pd.DataFrame(trace.disturbance, index=t_s, columns=list(DISTURBANCE_COLUMNS))
    if trace.imu is not None and len(trace.imu):
        imu = trace.imu
        tables["imu"] = pd.DataFrame({"wz": -imu[:, 1], "ax": imu[:, 2], "ay": imu[:, 3]},
                                     index=pd.Index(imu[:, 0], name="t_s"))
    if controller_table:
        table = pd.DataFrame(list(trace.infos), index=t_s)
        tables["controller"] = table[[c for c in _INFO_KEYS if c in table.columns]]
    return Recording(tables, meta)
