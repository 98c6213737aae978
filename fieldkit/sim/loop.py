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

One loop for every case: all plants advance in lockstep, a control interval
at a time (:mod:`fieldkit.sim.interval`: with a generated disturbance the
water and the RK4 steps of every run in one compiled call, else the water on
numpy arrays and the plant steps in C or numpy), one run being a batch of
one; each run draws its own seeded noise, so run ``j`` of a batch equals the
single run (bit for bit on the compiled path, to rounding on numpy's).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import pandas as pd

from fieldkit.errors import ConfigError, SimulationError
from fieldkit.model.params import VesselParams
from fieldkit.recording.recording import STATE_COLUMNS, THRUST_COLUMNS, Recording
from fieldkit.sim.interval import make_interval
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


def _info_row(info: dict[str, Any]) -> dict[str, Any]:
    row = {"solve_ms": info.get("solve_ms", np.nan), "status": str(info.get("status", "ok"))}
    if "relaxed" in info:
        row["relaxed"] = bool(info["relaxed"])
    return row


def run_closed_loop(plants: Sequence[Plant], controllers: Sequence[Any] | HeldThrust,
                    disturbance: DisturbanceSource, reference: Any, x0: np.ndarray, n_steps: int, *,
                    dt_plant: float = 0.01, dt_control: float = 0.1, imu_rate_hz: float | None = 50.0,
                    progress: Callable[[float], None] | None = None, plant_code: str = "auto") -> list[LoopTrace]:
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
        plant_code: ``"auto"``: a generated disturbance and the plants in one compiled call per control
            interval when a C compiler works (:class:`~fieldkit.sim.interval.CompiledInterval`), else numpy;
            ``"numpy"``: the numpy reference (:class:`~fieldkit.sim.interval.NumpyInterval`).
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
            imu_every, progress, plant_code)
    traces = _loop(*args)
    if hasattr(controllers, "finish"):
        controllers.finish()
    if progress is not None:
        progress(1.0)
    return traces


def _loop(plants: Sequence[Plant], controllers: Any, dist: Any, reference: Any, x0: np.ndarray, n: int,
          substeps: int, dt_plant: float, dt_control: float, imu_every: int | None,
          progress: Callable[[float], None] | None, plant_code: str) -> list[LoopTrace]:
    """All runs in lockstep on arrays of one entry per run; one run is a batch of one.

    The plants and the water advance a control interval at a time (:mod:`fieldkit.sim.interval`):
    in one compiled call for a generated disturbance, else on numpy arrays (the reference).
    """
    R = len(plants)
    vec = np.array([pl.params.to_vector() for pl in plants])
    fmax = vec[:, 8][:, None]
    gains = np.array([pl.thrust_gains for pl in plants])  # (R, 4)
    held = isinstance(controllers, HeldThrust)
    batch = not held and hasattr(controllers, "step_batch")
    x = np.array(x0, dtype=float, order="C")  # (R, 6), advanced in place
    states, thrusts, dist_rows = np.zeros((R, n, 6)), np.zeros((R, n, 4)), np.zeros((R, n, 5))
    infos: list[list[dict]] = [[] for _ in range(R)]
    imu = None if imu_every is None else np.zeros((R, n * len(range(0, substeps, imu_every)), 4))  # t, -r, ax, ay
    plant = make_interval(dist, vec, dt_plant, substeps, x, dist_rows, imu, imu_every, plant_code)
    try:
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
            plant.advance(k, t, F * gains)
            x[:, 2] = (x[:, 2] + np.pi) % (2.0 * np.pi) - np.pi
            if progress is not None and k % 50 == 0:
                progress(k / n)
    finally:  # the process keeps the state the runs reached, also after an error
        plant.finish()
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
