"""One closed-loop replay split at its simulation, and several replays simulated in one lockstep loop.

:func:`prepare` does everything of :func:`~fieldkit.replay.counterfactual.replay_closed_loop` before
the simulation (reconstruction, water, controllers, start), :func:`finish` everything after it (the runs
as recordings, metrics, closure error, bands). :func:`replay_lockstep` prepares several recordings, runs
all their runs in one :func:`~fieldkit.sim.loop.run_closed_loop` (the controllers of one kind in one
compiled call per step) and finishes each: the twin calibration's replays of its twin logs, which were
simulated one after another. Each run draws nothing at random and a batch steps every run as a batch of
one would, so every result equals the one-by-one replay's to rounding.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from fieldkit.control.registry import batch_controllers
from fieldkit.model.paramfile import ParameterFile
from fieldkit.model.params import VesselParams
from fieldkit.recording.recording import STATE_COLUMNS, Recording
from fieldkit.replay.deployed import ObservedBound, build_controller, deployed_controllers, observed_bound
from fieldkit.replay.ensemble import Member, draw_parameter_sets
from fieldkit.replay.logged import logged_reference, reference_for
from fieldkit.replay.pipeline import (
    TrueWater,
    _checked_names,
    _member_runs,
    _reconstructions,
    _replay_info,
    _run_water,
    _summarise,
    _table_source,
    _water,
    _water_name,
    source_name,
)
from fieldkit.replay.reconstruct import logged_table
from fieldkit.replay.result import ReplayResult
from fieldkit.sim.loop import Plant, run_closed_loop

__all__ = ["prepare", "finish", "replay_lockstep", "Setup"]


@dataclass(frozen=True)
class Setup:
    """One recording's replay up to its simulation: the runs' plants, controllers, water, reference and start.

    :func:`replay_lockstep` simulates the setups of several recordings in one lockstep loop; :func:`finish`
    turns a setup's traces into its result either way.
    """

    rec: Recording
    tab: pd.DataFrame
    names: tuple[str, ...]
    logged_name: str
    pfile: ParameterFile
    members: list[Member]
    tau: pd.DataFrame
    window: Any
    bound: ObservedBound
    runs_per_member: tuple[str, ...]
    deployed: dict[str, Any]
    reference: Any
    n: int
    plants: list[Plant]
    controllers: list[Any]
    start: np.ndarray
    disturbance: Any
    ensemble: int | None
    seed: int
    info: dict[str, Any]
    forces: np.ndarray | None  # (runs, samples, 3) inertial, or None for a generated water (:class:`TrueWater`)
    currents: np.ndarray | None
    generated: Any
    dt_plant: float

    def water(self) -> Any:
        """The disturbance source of the setup's runs."""
        if self.forces is None:
            return self.generated
        return _table_source(self.tab, self.forces, self.currents, self.dt_plant, self.n * self.substeps)

    @property
    def substeps(self) -> int:
        return int(round(self.info["dt_control"] / self.dt_plant))


def prepare(rec: Recording, controllers: Sequence[str], parameters: ParameterFile | None,
             logged_controller: str | None, ensemble: int | None, seed: int, disturbance: Any, window_s: Any,
             solver: str | None, config: Any, dt_plant: float, dt_control: float, w_bar: str,
             x0: Sequence[float] | None, current: str, fits: dict[bytes, Any] | None = None) -> Setup:
    """Everything of :func:`replay_closed_loop` before its simulation (the arguments are its own; ``fits``:
    the sine fits of references prepared before, see :func:`~fieldkit.replay.logged.reference_for`)."""
    names, logged_name = _checked_names(rec, controllers, logged_controller, current, disturbance)
    pfile = parameters or ParameterFile(VesselParams())
    members: list[Member] = [Member(pfile.params, pfile.thrust_gains, {})]
    if ensemble is not None:
        members += draw_parameter_sets(pfile, ensemble, seed)
    tab = logged_table(rec)
    t0 = float(tab.index[0])
    nominal = pfile.params
    taus = _reconstructions(rec, pfile, members, window_s, tab)
    window = taus[0].attrs["window_s"]
    bound = observed_bound(taus[0], nominal)
    runs_per_member = tuple(dict.fromkeys((logged_name, *names)))
    deployed = deployed_controllers(runs_per_member, rec, config, solver, w_bar, bound)
    reference = reference_for(logged_reference(rec, t0), deployed.values(), fits)
    n = int(np.floor((tab.index[-1] - t0) / dt_control + 1e-9)) + 1
    forces = currents = generated = None
    if isinstance(disturbance, TrueWater):
        generated, taus[0] = _run_water(disturbance, taus, members, rec, tab, len(runs_per_member), current,
                                        dt_plant, n * int(round(dt_control / dt_plant)))
    else:
        forces, currents, taus[0] = _water(disturbance, taus, members, rec, tab, len(runs_per_member), current)
    plants = [Plant(m.params, m.thrust_gains) for m in members for _ in runs_per_member]
    ctrls = [build_controller(deployed[name], nominal) for _ in members for name in runs_per_member]
    start = tab[list(STATE_COLUMNS)].to_numpy(float)[0] if x0 is None else np.asarray(x0, float)
    info = {"w_bar": w_bar, "current": current, "dt_control": dt_control}
    return Setup(rec, tab, names, logged_name, pfile, members, taus[0], window, bound, runs_per_member, deployed,
                  reference, n, plants, ctrls, start, disturbance, ensemble, seed, info, forces, currents, generated,
                  dt_plant)


def finish(setup: Setup, traces: Sequence[Any], t_start_s: float, source: str | None) -> ReplayResult:
    """The result of ``setup`` from its runs' traces (before a calibration and the verdicts)."""
    rec, dt_control = setup.rec, setup.info["dt_control"]
    t0 = float(setup.tab.index[0])
    per_member = _member_runs(traces, setup.plants, setup.runs_per_member, setup.reference, t0,
                              {"replayed": source or source_name(rec), "dt_plant": setup.dt_plant,
                               "dt_control": dt_control, "t0_ns": int(rec.meta.get("t0_ns", 0) or 0),
                               "disturbance": _water_name(setup.disturbance)})
    info = _replay_info(setup.window, setup.tau, setup.info["w_bar"], setup.bound, setup.deployed, setup.reference,
                        setup.disturbance, setup.info["current"], float((setup.n - 1) * dt_control))
    return _summarise(rec, setup.tab, per_member, setup.members, setup.names, setup.logged_name, setup.tau,
                      setup.pfile, setup.ensemble, setup.seed, t_start_s, source, info)


def replay_lockstep(recs: Sequence[Recording], controllers: Sequence[str] = ("mpc", "mpc-cbf"), *,
                    parameters: ParameterFile | None = None, logged_controller: str | None = None,
                    disturbance: Any = "reconstructed", solver: str | None = None, config: Any = None,
                    t_start_s: float = 0.0, dt_plant: float = 0.01, dt_control: float = 0.1,
                    w_bar: str = "deployed", current: str = "estimated",
                    progress: Callable[[float], None] | None = None) -> list[ReplayResult]:
    """:func:`~fieldkit.replay.counterfactual.replay_closed_loop` of each of ``recs`` (no ensemble, no
    calibration; the same arguments), every run of every recording in one lockstep loop.

    The recordings must share their time axis and reference (the twin logs of one calibration do); others
    are replayed one after another, with the same results. The results are in the order of ``recs``;
    ``progress`` is called with the fraction done (set-ups, the loop, the results).
    """
    say = progress or (lambda fraction: None)
    setups = []
    fits: dict[bytes, Any] = {}  # the twin logs share one reference: its sine is fitted once
    for i, rec in enumerate(recs):  # the set-ups are the first fifth of the work, the loop most of the rest
        setups.append(prepare(rec, controllers, parameters, logged_controller, None, 0, disturbance, None, solver,
                              config, dt_plant, dt_control, w_bar, None, current, fits))
        say((i + 1) / len(recs) * 0.2)
    if not setups:
        return []
    if not _shareable(setups):
        out = []
        for i, s in enumerate(setups):
            out.append(finish(s, _simulate([s], dt_plant, dt_control, None), t_start_s, None))
            say(0.2 + 0.8 * (i + 1) / len(setups))
        return out
    traces = _simulate(setups, dt_plant, dt_control, lambda f: say(0.2 + 0.7 * f))
    out, first = [], 0
    for i, s in enumerate(setups):
        out.append(finish(s, traces[first:first + len(s.plants)], t_start_s, None))
        first += len(s.plants)
        say(0.9 + 0.1 * (i + 1) / len(setups))
    return out


def _shareable(setups: Sequence[Setup]) -> bool:
    """One loop can run them all: table water, one time axis, one reference (the same table, the same kind)."""
    a = setups[0]
    ref_a = a.rec.table("reference")
    kinds_a = sorted(str(d.cbf.barrier) for d in a.deployed.values() if d.cbf is not None)
    for s in setups:
        if s.forces is None or s.n != a.n or (s.currents is None) != (a.currents is None):
            return False
        if not np.array_equal(s.tab.index.to_numpy(float), a.tab.index.to_numpy(float)):
            return False
        if sorted(str(d.cbf.barrier) for d in s.deployed.values() if d.cbf is not None) != kinds_a:
            return False
        if s is not a and not s.rec.table("reference").equals(ref_a):
            return False
    return True


def _simulate(setups: Sequence[Setup], dt_plant: float, dt_control: float,
              progress: Callable[[float], None] | None) -> list[Any]:
    """The traces of every run of ``setups`` (sharing time axis and reference), simulated in one loop."""

    a = setups[0]
    if len(setups) == 1:
        water = a.water()
        start = a.start
    else:
        forces = np.concatenate([s.forces for s in setups if s.forces is not None])
        currents = None if a.currents is None else np.concatenate([s.currents for s in setups
                                                                   if s.currents is not None])
        water = _table_source(a.tab, forces, currents, dt_plant, a.n * a.substeps)
        start = np.concatenate([np.tile(np.asarray(s.start, float), (len(s.plants), 1)) for s in setups])
    plants = [p for s in setups for p in s.plants]
    ctrls = batch_controllers([c for s in setups for c in s.controllers])
    return run_closed_loop(plants, ctrls, water, a.reference, start, a.n, dt_plant=dt_plant, dt_control=dt_control,
                           imu_rate_hz=None, progress=progress)
