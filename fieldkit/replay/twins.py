"""The twins of a trial for :mod:`fieldkit.replay.calibrate`: their boats, their water and their logs' sensor error.

Each piece draws from the caller's generator in a fixed order, so a
calibration with one seed makes the same twins every time:

- :func:`_boats`: the twins' true boats, from the identification's covariance
  inflated by :data:`COV_INFLATION` (or each parameter perturbed by
  :data:`DEFAULT_REL_STD` without one);
- :func:`fitted_water` (``water="process"``): fieldkit's disturbance model at
  the level and direction of the reconstruction; :func:`_water`
  (``water="table"``): the reconstruction itself, shifted and reversed;
- :func:`_slow_residual`, :func:`_drifted`, :func:`_noisy`: the slow part of the
  trial's log − closure residual and white odometry noise laid on a twin's log;
- :func:`_replay_twins`: the pipeline on the twin logs, one group of them per worker, each group in one
  lockstep loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pandas as pd

from fieldkit.model.paramfile import ParameterFile
from fieldkit.model.params import PARAM_NAMES, VesselParams
from fieldkit.recording.recording import STATE_COLUMNS, Recording

__all__ = ["fitted_water", "replace_state", "COV_INFLATION", "DEFAULT_REL_STD"]

#: Factor on the identification's covariance for the twins' boats (variance; 4 = twice the standard deviation).
COV_INFLATION = 4.0
#: Relative standard deviation of every parameter of a twin's boat when the parameter file has no covariance.
DEFAULT_REL_STD = 0.05
#: The differences a twin replay predicts (MAE and effort, in % of the closure run's).
_METRICS = ("mae_pct", "effort_pct")


def _boats(pfile: ParameterFile, k: int, rng: np.random.Generator) -> list[tuple[VesselParams, tuple]]:
    from fieldkit.replay.ensemble import draw_parameter_sets

    if pfile.cov is not None and pfile.cov_names:
        wide = replace(pfile, cov=np.asarray(pfile.cov, float) * COV_INFLATION)
        return [(m.params, m.thrust_gains) for m in draw_parameter_sets(wide, k, int(rng.integers(2**31)))]
    base = pfile.params
    out = []
    for _ in range(k):
        scale = np.exp(DEFAULT_REL_STD * rng.standard_normal(len(PARAM_NAMES)))
        out.append((replace(base, **{n: getattr(base, n) * float(f) for n, f in zip(PARAM_NAMES, scale)}),
                    pfile.thrust_gains))
    return out


def _water(tau: pd.DataFrame, k: int, rng: np.random.Generator) -> list[np.ndarray]:
    """``k`` waters ``(n, 3)`` force or ``(n, 5)`` force + current: the trial's, shifted (and reversed)."""
    cols = ["X_res", "Y_res", "N_res", "uc", "vc"] if "X_res" in tau.columns else ["X", "Y", "N"]
    water = tau[cols].to_numpy(float)
    n = len(water)
    out = []
    for j in range(k):
        lag = int(rng.integers(n // 5, max(n // 5 + 1, 4 * n // 5)))
        f = np.roll(water, lag, axis=0)
        out.append(f[::-1].copy() if j % 2 else f)
    return out


def fitted_water(tau: pd.DataFrame, table: pd.DataFrame, params: VesselParams, seeds: int = 4) -> Any:
    """fieldkit's disturbance model (DESIGN §5: waves, wind, current) at the level and direction of ``tau``.

    The direction of all three is that of the mean reconstructed inertial
    force; the scale makes the model's lumped force, felt along the logged
    track, as strong (RMS, horizontal) as the reconstructed one (every force
    and the current speed scale linearly with it).
    """
    from fieldkit.replay.inertial import coriolis_force
    from fieldkit.sim import get_scenario
    from fieldkit.sim.disturbances import DisturbanceProcess

    base = get_scenario("paper")
    X, Y = tau["X"].to_numpy(float), tau["Y"].to_numpy(float)
    direction = float(math.atan2(np.mean(Y), np.mean(X))) if np.hypot(np.mean(X), np.mean(Y)) > 0 else math.pi / 2
    assert base.waves is not None and base.wind is not None and base.current is not None
    model = replace(base, waves=replace(base.waves, direction=direction), wind=replace(base.wind, direction=direction),
                    current=replace(base.current, direction=direction), scale=1.0)
    psi = table["psi"].to_numpy(float)
    nu = table[["u", "v", "r"]].to_numpy(float)
    dt = float(np.median(np.diff(table.index.to_numpy(float))))
    proc = DisturbanceProcess(model.waves, model.wind, model.current, 1.0, list(range(seeds)))
    D = np.array([params.d11, params.d22, params.d33])
    power = []
    for k in range(len(psi)):
        nu_c, f = proc.step(dt, np.full(seeds, psi[k]), np.full(seeds, nu[k, 0]), np.full(seeds, nu[k, 1]))
        nc = np.stack([np.asarray(nu_c[0]), np.asarray(nu_c[1]), np.zeros(seeds)], axis=1)
        nuk = np.repeat(nu[k][None], seeds, axis=0)
        lumped = np.stack([np.asarray(f[0]), np.asarray(f[1]), np.asarray(f[2])], axis=1) + D * nc \
            + coriolis_force(nuk, params) - coriolis_force(nuk - nc, params)
        power.append(np.sum(lumped[:, :2] ** 2, axis=1))
    model_rms = float(np.sqrt(np.mean(power)))
    trial_rms = float(np.sqrt(np.mean(X**2 + Y**2)))
    return replace(model, scale=trial_rms / model_rms if model_rms > 0 else 0.0)


def _noisy(state: pd.DataFrame, std: np.ndarray, rng: np.random.Generator) -> pd.DataFrame:
    from fieldkit.model.frames import wrap_angle

    out = state.copy()
    cols = list(STATE_COLUMNS)
    out[cols] = state[cols].to_numpy(float) + rng.standard_normal((len(state), 6)) * std
    out["psi"] = wrap_angle(out["psi"].to_numpy(float))
    return out


def _slow_residual(result: Any, tab: pd.DataFrame) -> np.ndarray:
    """The slow part of log − closure replay in x, y [m] at the log's times: drift plus model error.

    What the closure error reveals, kept as a time series so the twins' logs
    carry an error of the same size and spectrum (shifted in time).
    """
    from fieldkit.replay.filters import savgol_filter

    closure = result.runs["closure"].table("state")
    t = tab.index.to_numpy(float)
    res = np.stack([tab[c].to_numpy(float) - np.interp(t, closure.index.to_numpy(float), closure[c].to_numpy(float))
                    for c in ("x", "y")], axis=1)
    dt = float(np.median(np.diff(t)))
    w = int(round(5.0 / dt)) | 1
    return savgol_filter(res, w, 2, axis=0, mode="interp") if len(res) > w else np.zeros_like(res)


def _drifted(state: pd.DataFrame, drift: np.ndarray) -> pd.DataFrame:
    out = state.copy()
    n = min(len(out), len(drift))
    out.iloc[:n, out.columns.get_loc("x")] += drift[:n, 0]
    out.iloc[:n, out.columns.get_loc("y")] += drift[:n, 1]
    return out


def replace_state(rec: Recording, state: pd.DataFrame) -> Recording:
    tables = dict(rec.tables)
    tables["state"] = state
    return Recording(tables, rec.meta, rec.findings)


def _replay_twins(executor: Any, jobs: list[_TwinJob], progress: Callable[[float], None] | None
                  ) -> dict[int, tuple[float, dict[str, dict[str, float]]]]:
    """The pipeline on every twin log, by job position; progress runs over the second half.

    The logs are cut into groups; a group's replays run in one lockstep loop (the pipeline passed in is
    :func:`~fieldkit.replay.lockstep.replay_lockstep`), each as it would alone. In process there is one
    group, which reports its progress (no silent stretch). With an executor whose workers are other
    processes, there is one group per worker and one more that this process replays meanwhile (reporting
    its progress); the results are the same.
    """
    from fieldkit.study.beside import Beside, runs_elsewhere

    predictions: dict[int, tuple[float, dict[str, dict[str, float]]]] = {}
    if not jobs:
        return predictions
    lanes = int(getattr(executor, "workers", 1) or 1) + 1 if runs_elsewhere(executor) else 1
    groups = _groups(len(jobs), lanes)
    *remote, local = groups
    share = len(local) / len(jobs)
    report = None if progress is None else (lambda f: progress(0.5 + 0.5 * share * f))
    elsewhere = Beside(executor, _replay_twin_group, [_TwinGroup(tuple(jobs[i] for i in g)) for g in remote])
    predictions.update(zip(local, _replay_twin_group(_TwinGroup(tuple(jobs[i] for i in local), report))))
    for group, group_predictions in zip(remote, elsewhere.result()):
        predictions.update(zip(group, group_predictions))
    if progress is not None:
        progress(1.0)
    return predictions


def _groups(n: int, workers: int) -> list[list[int]]:
    """``range(n)`` cut into ``min(workers, n)`` contiguous groups whose sizes differ by one at most."""
    count = max(1, min(workers, n))
    cuts = [round(i * n / count) for i in range(count + 1)]
    return [list(range(cuts[i], cuts[i + 1])) for i in range(count) if cuts[i + 1] > cuts[i]]


@dataclass(frozen=True)
class _TwinJob:
    """One twin's replay (run in a :class:`_TwinGroup`, a task an executor can run anywhere)."""

    replay: Any
    log: Recording
    controllers: tuple[str, ...]
    parameters: ParameterFile
    logged_controller: str
    config: Any
    solver: str | None
    w_bar: str
    t_start_s: float
    dt_plant: float
    dt_control: float


@dataclass(frozen=True)
class _TwinGroup:
    """Twin replays run together in one lockstep loop, as one task of an executor (``progress`` only in
    process: called with the fraction of the group done)."""

    jobs: tuple[_TwinJob, ...]
    progress: Callable[[float], None] | None = None


def _replay_twin_group(group: _TwinGroup) -> list[tuple[float, dict[str, dict[str, float]]]]:
    """The pipeline on the group's twin logs: per log, its closure error and its predicted changes."""
    job = group.jobs[0]
    preds = job.replay([j.log for j in group.jobs], job.controllers, parameters=job.parameters,
                       logged_controller=job.logged_controller, config=job.config, solver=job.solver,
                       w_bar=job.w_bar, t_start_s=job.t_start_s, dt_plant=job.dt_plant, dt_control=job.dt_control,
                       progress=group.progress)
    return [(float(pred.info["closure_error_m"]),
             {n: {m: float(pred.differences[n][m]) for m in _METRICS} for n in job.controllers}) for pred in preds]

