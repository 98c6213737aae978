"""Many open-loop runs at once, for Monte Carlo studies (e.g. of the identification).

:func:`simulate_excitation_batch` reproduces, run for run, what
``simulate(ExcitationController(duration, seed, params), get_scenario("excitation", scale),
duration_s=duration, seed=seed, params=params)`` returns (state, thrust and
disturbance tables; to ~1e-12, the only differences being numpy's and
math's last-bit rounding), but advances all runs together: one vectorised
RK4 step (the casadi-generated code of :class:`~fieldkit.model.VesselModel`,
with one parameter set per run) and one :class:`~fieldkit.sim.disturbances.DisturbanceProcess` in batch
mode, which draws each run's noise from its own seeded generator in the same
order as a single run (the closed-loop core of :mod:`fieldkit.sim.loop` with
held commands). 200 ten-minute runs take about two minutes instead of a few
minutes each.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fieldkit.control.excitation import excitation_signal
from fieldkit.errors import SimulationError
from fieldkit.model.params import VesselParams
from fieldkit.recording.recording import Recording
from fieldkit.sim.loop import GeneratedDisturbance, HeldThrust, Plant, build_recording, run_closed_loop
from fieldkit.sim.scenarios import Scenario, get_scenario

__all__ = ["simulate_held_batch", "simulate_excitation_batch"]


def simulate_held_batch(thrust: np.ndarray, scenario: Scenario, seeds: Sequence[int],
                        params: Sequence[VesselParams], *, dt_plant: float = 0.01, dt_control: float = 0.1,
                        controller: str = "held") -> list[Recording]:
    """Simulate ``len(seeds)`` runs of held thrust ``thrust`` (shape (runs, n, 4)) under ``scenario``.

    Run ``j`` uses seed ``seeds[j]`` and parameters ``params[j]``; returns
    recordings with ``state``, ``thrust`` and ``disturbance`` tables.
    """
    seeds = [int(s) for s in seeds]
    R = len(seeds)
    thrust = np.asarray(thrust, float)
    if len(params) != R or thrust.shape[0] != R:
        raise SimulationError(f"got {len(params)} parameter sets and {thrust.shape[0]} thrust tables for {R} seeds")
    n = thrust.shape[1]
    fmax = np.array([p.f_max for p in params])[:, None, None]
    thrust = np.clip(thrust, -fmax, fmax)
    plants = [Plant(p) for p in params]
    dist = GeneratedDisturbance(scenario.disturbance(seeds))
    traces = run_closed_loop(plants, HeldThrust(thrust), dist, None, np.asarray(scenario.x0, float), n,
                             dt_plant=dt_plant, dt_control=dt_control, imu_rate_hz=None)
    out = []
    for trace, seed, p in zip(traces, seeds, params):
        meta = {"source": "simulation", "scenario": scenario.name, "scale": scenario.scale, "seed": seed,
                "controller": controller, "params": p.as_dict(), "dt_plant": dt_plant,
                "dt_control": dt_control, "t0_ns": 0}
        out.append(build_recording(trace, dt_control, meta, controller_table=False))
    return out


def simulate_excitation_batch(seeds: Sequence[int], *, scale: float = 0.3, duration_s: float = 600.0,
                              params: VesselParams | Sequence[VesselParams] | None = None,
                              scenario: Scenario | None = None, dt_plant: float = 0.01,
                              dt_control: float = 0.1) -> list[Recording]:
    """Excitation runs for every seed, as :func:`fieldkit.sim.simulate` would make them one by one.

    ``params`` is one parameter set for all runs or one per run (the truth of each run).
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        return []
    scenario = scenario or get_scenario("excitation", scale)
    plist = list(params) if isinstance(params, Sequence) else [params or VesselParams()] * len(seeds)
    if len(plist) != len(seeds):
        raise SimulationError(f"got {len(plist)} parameter sets for {len(seeds)} seeds")
    n = int(round(duration_s / dt_control))
    thrust = np.stack([excitation_signal(duration_s, dt_control, s, p)[1][:n] for s, p in zip(seeds, plist)])
    return simulate_held_batch(thrust, scenario, seeds, plist, dt_plant=dt_plant, dt_control=dt_control,
                               controller="excitation")
