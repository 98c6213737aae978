"""Many open-loop runs at once, for Monte Carlo studies (e.g. of the identification).

:func:`simulate_excitation_batch` reproduces, run for run, what
``simulate(ExcitationController(duration, seed, params), get_scenario("excitation", scale),
duration_s=duration, seed=seed, params=params)`` returns (state, thrust and
disturbance tables; to ~1e-12, the only differences being numpy's and
math's last-bit rounding), but advances all runs together: one vectorised
RK4 step (the casadi-generated code of :class:`~fieldkit.model.VesselModel`,
with one parameter set per run) and one :class:`~fieldkit.sim.disturbances.DisturbanceProcess` in batch
mode, which draws each run's noise from its own seeded generator in the same
order as a single run. 200 ten-minute runs take about two minutes instead of
a few minutes each.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from fieldkit.errors import SimulationError
from fieldkit.io.recording import STATE_COLUMNS, THRUST_COLUMNS, Recording
from fieldkit.model.params import VesselParams
from fieldkit.sim.excitation import excitation_signal
from fieldkit.sim.scenarios import Scenario, get_scenario

__all__ = ["simulate_held_batch", "simulate_excitation_batch"]


def simulate_held_batch(thrust: np.ndarray, scenario: Scenario, seeds: Sequence[int],
                        params: Sequence[VesselParams], *, dt_plant: float = 0.01, dt_control: float = 0.1,
                        controller: str = "held") -> list[Recording]:
    """Simulate ``len(seeds)`` runs of held thrust ``thrust`` (shape (runs, n, 4)) under ``scenario``.

    Run ``j`` uses seed ``seeds[j]`` and parameters ``params[j]``; returns
    recordings with ``state``, ``thrust`` and ``disturbance`` tables.
    """
    from fieldkit.compile.codegen import to_python
    from fieldkit.model.dynamics import casadi_rk4

    seeds = [int(s) for s in seeds]
    R = len(seeds)
    if len(params) != R or thrust.shape[0] != R:
        raise SimulationError(f"got {len(params)} parameter sets and {thrust.shape[0]} thrust tables for {R} seeds")
    substeps = int(round(dt_control / dt_plant))
    n = thrust.shape[1]
    fmax = np.array([p.f_max for p in params])[:, None, None]
    thrust = np.clip(thrust, -fmax, fmax)
    p_cols = tuple(np.array([p.to_vector()[i] for p in params]) for i in range(9))
    rk4 = to_python(casadi_rk4(), "numpy")
    dist = scenario.disturbance(seeds)
    x = np.tile(np.asarray(scenario.x0, float), (R, 1)).T.copy()  # (6, R)
    states, dist_rows = np.zeros((R, n, 6)), np.zeros((R, n, 5))
    h = (dt_plant,)
    for k in range(n):
        states[:, k] = x.T
        f = thrust[:, k].T
        acc = np.zeros((5, R))
        for _ in range(substeps):
            nu_c, tau = dist.step(dt_plant, x[2], x[3], x[4])
            x = np.array(rk4(x, f, p_cols, nu_c, tau, h)[0])
            acc[:3] += tau
            acc[3:] += dist.current_inertial()
        if not np.all(np.isfinite(x)):
            raise SimulationError(f"batched simulation diverged at t={k * dt_control:.1f} s")
        dist_rows[:, k] = (acc / substeps).T
        x[2] = (x[2] + np.pi) % (2.0 * np.pi) - np.pi
    t_s = pd.Index(np.arange(n) * dt_control, name="t_s")
    out = []
    for j, (seed, p) in enumerate(zip(seeds, params)):
        tables = {"state": pd.DataFrame(states[j], index=t_s, columns=list(STATE_COLUMNS)),
                  "thrust": pd.DataFrame(thrust[j], index=t_s, columns=list(THRUST_COLUMNS)),
                  "disturbance": pd.DataFrame(dist_rows[j], index=t_s, columns=["X", "Y", "N", "uc", "vc"])}
        meta = {"source": "simulation", "scenario": scenario.name, "scale": scenario.scale, "seed": seed,
                "controller": controller, "params": p.as_dict(), "dt_plant": dt_plant,
                "dt_control": dt_control, "t0_ns": 0}
        out.append(Recording(tables, meta))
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
