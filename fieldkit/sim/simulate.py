"""Closed-loop simulation under a scenario: plant at 100 Hz, controller at 10 Hz with zero-order hold.

:func:`simulate` runs one controller, :func:`simulate_many` many runs in
lockstep (one controller and seed per run, the plants stepped together), both
through the core of :mod:`fieldkit.sim.loop`. :func:`scenario_controller`
builds a registered controller for a scenario (the CBF filters get the
scenario's disturbance bound).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from fieldkit.control.base import Controller
from fieldkit.errors import ConfigError, SimulationError
from fieldkit.model.params import VesselParams
from fieldkit.recording.recording import Recording
from fieldkit.sim.disturbances import DisturbanceProcess
from fieldkit.sim.loop import GeneratedDisturbance, Plant, build_recording, run_closed_loop
from fieldkit.sim.scenarios import Scenario
from fieldkit.validate import check_duration, check_seed

__all__ = ["simulate", "simulate_many", "scenario_controller"]


def _steps(scenario: Scenario, duration_s: float | None, dt_plant: float, dt_control: float) -> tuple[float, int]:
    try:
        duration_s = check_duration("the run duration",
                                    float(scenario.duration_s if duration_s is None else duration_s), dt_control)
    except ConfigError as err:
        raise SimulationError(str(err)) from None
    ratio = dt_control / dt_plant
    if dt_plant <= 0 or abs(ratio - round(ratio)) > 1e-9:
        raise SimulationError("the control period must be a whole multiple of the plant step")
    return duration_s, int(round(duration_s / dt_control))


def _gains(thrust_gains: Sequence[float] | None) -> tuple[float, float, float, float]:
    g = [1.0] * 4 if thrust_gains is None else [float(x) for x in thrust_gains]
    if len(g) != 4:
        raise ConfigError(f"thrust gains must be four numbers (f1..f4), got {len(g)}")
    return (g[0], g[1], g[2], g[3])


def _meta(scenario: Scenario, seed: int, controller: Controller, reference: Any, plant: Plant,
          dt_plant: float, dt_control: float) -> dict[str, Any]:
    meta = {"source": "simulation", "scenario": scenario.name, "scale": scenario.scale, "seed": seed,
            "controller": controller.name, "reference": reference.name, "params": plant.params.as_dict(),
            "dt_plant": dt_plant, "dt_control": dt_control, "t0_ns": 0}
    if plant.thrust_gains != (1.0, 1.0, 1.0, 1.0):
        meta["thrust_gains"] = list(plant.thrust_gains)
    from fieldkit.control.registry import controller_settings_of

    settings = controller_settings_of(controller)
    if settings:
        meta["controller_settings"] = settings  # logged on /controller/info: a replay runs what flew
    return meta


def simulate(controller: Controller, scenario: Scenario, *, duration_s: float | None = None,
             seed: int = 0, params: VesselParams | None = None, reference: Any = None,
             x0: Sequence[float] | None = None, dt_plant: float = 0.01, dt_control: float = 0.1,
             imu_rate_hz: float = 50.0, progress: Callable[[float], None] | None = None,
             thrust_gains: Sequence[float] | None = None) -> Recording:
    """Simulate ``controller`` on ``scenario`` and return the run as a :class:`Recording`.

    The controller is sampled every ``dt_control`` seconds and its thrust held
    (saturated to ±f_max) over the plant steps of ``dt_plant``. Tables: state,
    thrust (as commanded, saturated), reference, disturbance (ground truth,
    mean over each control period), imu and controller info. ``thrust_gains``
    (delivered/commanded, e.g. identified by ``fieldkit identify``) scale the
    force the plant receives. ``progress`` is called with the fraction done.
    """
    duration_s, n = _steps(scenario, duration_s, dt_plant, dt_control)
    seed = check_seed(seed)
    plant = Plant(params or VesselParams(), _gains(thrust_gains))
    reference = reference or scenario.reference
    x_init = np.asarray(scenario.x0 if x0 is None else x0, float)
    trace = run_closed_loop([plant], [controller], GeneratedDisturbance(scenario.disturbance(int(seed))), reference,
                            x_init, n, dt_plant=dt_plant, dt_control=dt_control, imu_rate_hz=imu_rate_hz,
                            progress=progress)[0]
    return build_recording(trace, dt_control, _meta(scenario, seed, controller, reference, plant, dt_plant,
                                                    dt_control), reference)


def simulate_many(controllers: Sequence[Controller], scenario: Scenario | Sequence[Scenario], seeds: Sequence[int], *,
                  params: VesselParams | Sequence[VesselParams] | None = None, duration_s: float | None = None,
                  reference: Any = None, x0: Sequence[float] | None = None, dt_plant: float = 0.01,
                  dt_control: float = 0.1, imu_rate_hz: float | None = 50.0,
                  thrust_gains: Sequence[float] | None = None,
                  progress: Callable[[float], None] | None = None, batch: bool = False,
                  plant_code: str = "auto") -> list[Recording]:
    """Run ``controllers[j]`` with seed ``seeds[j]`` for every ``j``, all plants advancing in lockstep.

    Equals ``[simulate(c, scenario, seed=s, ...) for c, s in zip(controllers, seeds)]``
    run for run (to rounding: the plants are stepped as arrays) but steps the
    plants and the disturbances of all runs together, so the cost per run is
    mostly the controllers'. Every controller must be its own object (each
    keeps its warm start). ``params`` is one parameter set or one per run;
    ``scenario`` one scenario or one per run, differing only in the
    disturbance scale (``get_scenario("paper", s)`` for the scales of a sweep).
    With ``batch`` the controllers are stepped together too
    (:func:`fieldkit.control.registry.batch_controllers`: one compiled call per
    step for the runs of one controller kind), with the same tables to rounding. ``plant_code`` is
    :func:`~fieldkit.sim.loop.run_closed_loop`'s (``"numpy"``: the plants' reference path).
    """
    seeds = [int(s) for s in seeds]
    controllers = list(controllers)
    if len(controllers) != len(seeds):
        raise SimulationError(f"got {len(controllers)} controllers for {len(seeds)} seeds")
    if len({id(c) for c in controllers}) != len(controllers):
        raise SimulationError("simulate_many needs one controller object per run (each keeps its warm start)")
    if not seeds:
        return []
    plist = list(params) if isinstance(params, Sequence) else [params or VesselParams()] * len(seeds)
    if len(plist) != len(seeds):
        raise SimulationError(f"got {len(plist)} parameter sets for {len(seeds)} seeds")
    scenarios = list(scenario) if isinstance(scenario, Sequence) else [scenario] * len(seeds)
    if len(scenarios) != len(seeds):
        raise SimulationError(f"got {len(scenarios)} scenarios for {len(seeds)} seeds")
    first = scenarios[0]
    if any(replace(sc, scale=first.scale) != first for sc in scenarios):
        raise SimulationError("the scenarios of one simulate_many call may differ only in the disturbance scale")
    duration_s, n = _steps(first, duration_s, dt_plant, dt_control)
    seeds = [check_seed(s) for s in seeds]
    gains = _gains(thrust_gains)
    plants = [Plant(p, gains) for p in plist]
    reference = reference or first.reference
    x_init = np.asarray(first.x0 if x0 is None else x0, float)
    scales = [sc.scale for sc in scenarios]
    if len(seeds) == 1:
        process = first.disturbance(seeds[0])
    else:
        process = DisturbanceProcess(first.waves, first.wind, first.current,
                                     first.scale if len(set(scales)) == 1 else scales, seeds)
    if batch:
        from fieldkit.control.registry import batch_controllers

        stepped: Any = batch_controllers(controllers)
    else:
        stepped = controllers
    traces = run_closed_loop(plants, stepped, GeneratedDisturbance(process), reference, x_init, n,
                             dt_plant=dt_plant, dt_control=dt_control, imu_rate_hz=imu_rate_hz, progress=progress,
                             plant_code=plant_code)
    return [build_recording(tr, dt_control, _meta(sc, s, c, reference, pl, dt_plant, dt_control), reference)
            for tr, sc, s, c, pl in zip(traces, scenarios, seeds, controllers, plants)]


def scenario_controller(name: str, params: VesselParams | None = None, scenario: Scenario | None = None,
                        solver: str | None = None, config: str | Path | None = None,
                        disturbance_bound: Any = None) -> Controller:
    """The registered controller ``name`` set up for ``scenario``.

    A CBF filter gets the robust margin w̄ of the scenario being run
    (:func:`fieldkit.sim.bounds.disturbance_bound`), or ``disturbance_bound``
    when given (anything with ``w_bar`` and ``w_bar_yaw``, e.g. a bound derived
    from a reconstructed disturbance); ``solver`` and ``config`` (a TOML file
    with ``[nmpc]``/``[cbf]`` tables) apply to the NMPC-based controllers.

    Raises:
        ConfigError: Unknown controller or solver, or settings for a controller without an NMPC.
    """
    from fieldkit.control.names import CBF_NAMES
    from fieldkit.control.nmpc_settings import SOLVERS
    from fieldkit.control.registry import make_controller

    if solver is not None and solver not in SOLVERS:
        raise ConfigError(f"unknown NMPC solver {solver!r}; choose one of: {', '.join(SOLVERS)}")
    params = params or VesselParams()
    bound = disturbance_bound
    if bound is None and scenario is not None and name in CBF_NAMES:  # only a CBF filter takes the margin
        from fieldkit.sim.bounds import disturbance_bound as scenario_bound

        bound = scenario_bound(scenario, params)
    return make_controller(name, params, solver=solver, config=config, disturbance_bound=bound)
