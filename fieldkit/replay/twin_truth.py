"""The first half of a twin calibration (:mod:`fieldkit.replay.calibrate`): the twins and their true runs.

What a twin is made of — its boat, its water, the controllers it runs and the reference it follows — needs
the trial's log and its reconstructed water τ̂, not the replay of the trial: :func:`plan_twins` draws it
right after the replay's set-up, and :func:`twin_truths` runs every twin under every controller (the
twins' truth). So the true runs can run in another process while this one replays the trial
(:func:`~fieldkit.replay.counterfactual.replay_closed_loop` with an executor); in one process they run
after it. The twins' logs and their replays, which need the trial's closure run, are the second half
(:func:`~fieldkit.replay.calibrate.twin_calibration`).

The plan draws its boats and its water seeds from the calibration's generator first, and carries the
generator on: the logs' drift and noise are drawn from it next, in the same order whichever process
ran the true runs, so a seed makes the same twins either way.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from fieldkit.model.paramfile import ParameterFile
from fieldkit.recording.recording import STATE_COLUMNS, Recording
from fieldkit.replay.twins import _boats, _water, fitted_water

__all__ = ["TwinPlan", "plan_twins", "twin_truths", "twin_log_reference", "TWIN_WATERS", "MAX_TWINS"]

#: The twins' water: fieldkit's disturbance model fitted to the reconstruction, or the reconstruction itself.
TWIN_WATERS: tuple[str, ...] = ("process", "table")

#: Most twins one calibration makes.
MAX_TWINS = 1000


@dataclass(frozen=True)
class _TwinSetup:
    """What every stage of one calibration shares: the trial's table, the controllers and the time grid.

    Attributes:
        tab: The trial's logged table (state, thrust) on its own times [s].
        t0: Its first time [s]; the twins run from 0.
        names: The controllers each twin runs, the logged one first.
        compared: The controllers compared with the logged one.
        deployed: The deployed settings per controller name.
        reference: The logged reference the twins follow.
        n: Control steps per run.
        substeps: Plant steps per control step.
    """

    tab: pd.DataFrame
    t0: float
    names: tuple[str, ...]
    compared: tuple[str, ...]
    deployed: dict[str, Any]
    reference: Any
    n: int
    substeps: int

    @property
    def logged(self) -> str:
        return self.names[0]


@dataclass(frozen=True)
class TwinPlan:
    """The ``k`` twins of one calibration before anything is run (picklable: a task of an executor).

    Attributes:
        setup: The controllers, reference and time grid every twin shares.
        parameters: The identified boat (the model inside every twin's controllers).
        boats: Each twin's true boat and thrust gains.
        water: The twins' water, one source for every (twin, controller) run.
        notes: What the calibration says about its water.
        rng: The calibration's generator after the boats and the water (the logs draw from it next).
        imu_rate_hz: The trial's IMU rate, at which the twins log one (None without an IMU).
        dt_plant, dt_control: Plant step and control period [s].
    """

    setup: _TwinSetup
    parameters: ParameterFile
    boats: tuple[tuple[Any, tuple], ...]
    water: Any
    notes: tuple[str, ...]
    rng: np.random.Generator
    imu_rate_hz: float | None
    dt_plant: float
    dt_control: float


def plan_twins(rec: Recording, tau: pd.DataFrame, *, parameters: ParameterFile, controllers: Sequence[str],
               logged_controller: str, k: int, seed: int = 0, config: Any = None, solver: str | None = None,
               dt_plant: float = 0.01, dt_control: float = 0.1, water: str = "process") -> TwinPlan:
    """The twins of ``rec``'s calibration from its reconstructed water ``tau`` (see the module docstring).

    Raises:
        ConfigError: ``k`` outside [2, :data:`MAX_TWINS`], or an unknown ``water``.
    """
    _check_twin_arguments(water, k)
    rng = np.random.default_rng([int(seed), 20261220])
    setup = _twin_setup(rec, controllers, logged_controller, config, solver, dt_plant, dt_control)
    boats = _boats(parameters, k, rng)
    twin_water, note = _twin_water(water, tau, setup, parameters, k, rng, dt_plant)
    return TwinPlan(setup, parameters, tuple(boats), twin_water, () if note is None else (note,), rng,
                    _imu_rate(rec), dt_plant, dt_control)


def twin_truths(plan: TwinPlan, progress: Callable[[float], None] | None = None) -> list[Any]:
    """Every twin under every controller of ``plan`` (twin-major, the logged controller first): the traces."""
    from fieldkit.control.registry import batch_controllers
    from fieldkit.replay.deployed import build_controller
    from fieldkit.sim.loop import Plant, run_closed_loop

    setup = plan.setup
    plants = [Plant(p, g) for p, g in plan.boats for _ in setup.names]
    # the twins' controllers of one kind step together (one compiled call per step; the tables of the runs alone)
    ctrls = batch_controllers([build_controller(setup.deployed[name], plan.parameters.params)
                               for _ in plan.boats for name in setup.names])
    x0 = setup.tab[list(STATE_COLUMNS)].to_numpy(float)[0]
    return run_closed_loop(plants, ctrls, plan.water, setup.reference, x0, setup.n, dt_plant=plan.dt_plant,
                           dt_control=plan.dt_control, imu_rate_hz=plan.imu_rate_hz, progress=progress)


def _check_twin_arguments(water: str, k: Any) -> None:
    from fieldkit.errors import ConfigError

    if water not in TWIN_WATERS:
        raise ConfigError(f"twin water must be one of {', '.join(TWIN_WATERS)}, got {water!r}")
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 2 <= k <= MAX_TWINS:
        raise ConfigError(f"a calibration needs at least 2 and at most {MAX_TWINS} twins, got {k!r}")


def twin_log_reference(rec: Recording, controllers: Sequence[str], logged_controller: str, config: Any = None,
                       solver: str | None = None, dt_control: float = 0.1) -> pd.DataFrame:
    """The reference table every twin log of ``rec``'s calibration carries, on the trial's clock: the logged
    reference as the twins followed it, sampled at their control instants (what a twin's replay fits its
    barrier's path to; :func:`fieldkit.demo.precompile_demo` builds that filter from it)."""
    setup = _twin_setup(rec, controllers, logged_controller, config, solver, dt_control / 10.0, dt_control)
    t = np.arange(setup.n) * dt_control
    return pd.DataFrame(setup.reference.state(t), index=pd.Index(t + setup.t0, name="t_s"),
                        columns=list(STATE_COLUMNS))


def _twin_setup(rec: Recording, controllers: Sequence[str], logged_controller: str, config: Any,
                solver: str | None, dt_plant: float, dt_control: float) -> _TwinSetup:
    from fieldkit.replay.deployed import deployed_controllers
    from fieldkit.replay.logged import logged_reference, reference_for
    from fieldkit.replay.reconstruct import logged_table

    tab = logged_table(rec)
    t0 = float(tab.index[0])
    names = tuple(dict.fromkeys((logged_controller, *controllers)))
    compared = tuple(c for c in controllers if c != logged_controller)
    deployed = deployed_controllers(names, rec, config, solver, "deployed")
    reference = reference_for(logged_reference(rec, t0), deployed.values())
    n = int(np.floor((tab.index[-1] - t0) / dt_control + 1e-9)) + 1
    substeps = int(round(dt_control / dt_plant))
    return _TwinSetup(tab, t0, names, compared, deployed, reference, n, substeps)


def _twin_water(water: str, tau: pd.DataFrame, setup: _TwinSetup, parameters: ParameterFile, k: int,
                rng: np.random.Generator, dt_plant: float) -> tuple[Any, str | None]:
    """The twins' water, one per (twin, controller) run, and the note that describes it (if any)."""
    from fieldkit.sim.loop import TableDisturbance

    names = setup.names
    if water == "process":
        from fieldkit.sim.disturbances import DisturbanceProcess
        from fieldkit.sim.loop import GeneratedDisturbance

        model = fitted_water(tau, setup.tab, parameters.params)
        seeds = [int(x) for x in rng.integers(2**31, size=k)]
        assert model.waves is not None
        process = GeneratedDisturbance(DisturbanceProcess(model.waves, model.wind, model.current, model.scale,
                                                          [sd for sd in seeds for _ in names]))
        return process, (f"twin water: fieldkit's disturbance model at scale {model.scale:.3f}, direction "
                         f"{math.degrees(model.waves.direction):.0f} deg (fitted to the reconstruction)")
    waters = _water(tau, k, rng)
    stacked = np.stack([w for w in waters for _ in names])
    t_tab = setup.tab.index.to_numpy(float) - setup.t0
    return TableDisturbance(t_tab, stacked[:, :, :3], dt_plant, setup.n * setup.substeps,
                            stacked[:, :, 3:] if stacked.shape[2] == 5 else None), None


def _imu_rate(rec: Recording) -> float | None:
    """The trial's IMU rate [Hz] (the twins log one at the same rate), or None without an IMU."""
    if rec.has("imu") and len(rec.table("imu")) > 2:
        imu_t = rec.table("imu").index.to_numpy(float)
        return float(round(1.0 / float(np.median(np.diff(imu_t))), 3))
    return None
