"""Twin calibration: the replay measures its own error on synthetic twins of the trial (DESIGN §7).

A band drawn from the parameter covariance alone holds the truth only when the
parameters are the only error; they rarely are. So the tool makes ``K``
synthetic **twins** of the trial where the truth is known, runs its own
pipeline on each, and widens the band by the spread of its own errors:

1. **The boat**: each twin's true boat is drawn from the identification's
   covariance (:func:`~fieldkit.replay.ensemble.draw_parameter_sets`, the
   covariance inflated by :data:`COV_INFLATION` because identification
   intervals are optimistic on windy days); without a covariance, the
   identified boat with every parameter perturbed by :data:`DEFAULT_REL_STD`.
2. **The water** (``water="process"``, the default): fieldkit's disturbance
   model (DESIGN §5: waves, wind, current as a velocity) with its direction and
   scale fitted to the reconstruction (:func:`fitted_water`), a fresh seed per
   twin — water that, like the river's, answers to how the boat moves (the
   wave encounter frequency, the relative wind, ν_r) and is rougher than any
   reconstruction of it. ``water="table"``: the trial's reconstructed water
   itself (residual force and current), circularly shifted and reversed; the
   twin study found it too kind (the pipeline recovers a smooth table almost
   exactly, so its bands held the truth in about half the trials).
3. **The log**: the twin is run under the logged controller (the deployed
   settings, the identified model inside the controller, as on the water) and
   every other controller on the same water — the twin's truth — and the
   logged-controller run gets white odometry noise at the level estimated from
   the trial's own log.
4. **The pipeline** (:func:`~fieldkit.replay.counterfactual.replay_closed_loop`,
   the same settings, no ensemble) replays the twin log; its error is
   e_k = predicted − true change, per controller, for MAE and effort.

The estimate stays the replay's own change; the 95 % band around it is a
t-prediction interval of the twins' errors: ± t₀.₉₇₅,K−1 · RMS(e) · √(1 + 1/K)
· κ, with κ = max(1, closure error of the trial / median closure error of
the twins): a trial the model reproduces worse than its twins gets a wider
band. The RMS holds the twins' mean error too: a bias is widened over, not
subtracted (subtracting a mean of K errors adds its own noise; the twin
study in ``scripts/bench_counterfactual.py`` found the point prediction
better than the bias-corrected one). The errors are taken against the true
change — what the boat would have done. Every twin log carries the slow part
of the trial's own log − closure residual (the odometry's drift plus the model
error the closure reveals), so the pipeline meets a log as imperfect as the
trial's. The change two *logs* would show (each with its sensors' error) is
kept beside it in ``errors`` (``*_measured``): on the bundled pair the two
logs share one odometry drift, and their own MAE change (−9.0 %) differs from
the true one (−10.2 %) by more than the replay's error.

**Assumptions**: the model structure is right (the twins use the same
model); the disturbance of the trial is statistically like its own
reconstruction; odometry noise is white (a slow drift is not simulated); the
twins differ from the trial only in what is drawn. What they cannot see (an
unmodelled effect) shows up as a closure error and through κ, and above
:data:`~fieldkit.replay.trust.CLOSURE_RATIO_MAX` the verdict is *not
trustworthy*.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pandas as pd

from fieldkit.model.paramfile import ParameterFile
from fieldkit.recording.recording import STATE_COLUMNS, Recording
from fieldkit.replay.twin_truth import (
    MAX_TWINS,
    TWIN_WATERS,
    TwinPlan,
    _TwinSetup,
    plan_twins,
    twin_log_reference,
    twin_truths,
)
from fieldkit.replay.twins import (
    _METRICS,
    COV_INFLATION,
    DEFAULT_REL_STD,
    _drifted,
    _noisy,
    _replay_twins,
    _slow_residual,
    _TwinJob,
    fitted_water,
    replace_state,
)

__all__ = ["TwinCalibration", "twin_calibration", "twin_log_reference", "fitted_water", "COV_INFLATION",
           "DEFAULT_REL_STD", "MAX_TWINS", "TWIN_WATERS", "TwinPlan", "plan_twins", "twin_truths"]


@dataclass(frozen=True)
class TwinCalibration:
    """The twins' errors and the calibrated bands.

    Attributes:
        k: Number of twins used (twins with failed solves are left out).
        errors: One row per (twin, controller): predicted and true changes [%] and their error.
        differences: Per controller and metric: ``{"median", "band95", "bias", "spread"}`` [%].
        closure_ratio: The trial's closure error over the twins' median closure error.
        twin_closure_m: Median closure error of the twins [m].
    """

    k: int
    errors: pd.DataFrame
    differences: dict[str, dict[str, dict[str, Any]]]
    closure_ratio: float
    twin_closure_m: float
    notes: tuple[str, ...] = field(default_factory=tuple)

    def to_dict(self) -> dict[str, Any]:
        return {"twins": self.k, "closure_ratio": self.closure_ratio, "twin_closure_error_m": self.twin_closure_m,
                "method": "twin calibration (t-prediction interval of the pipeline's own errors)",
                "cov_inflation": COV_INFLATION, "notes": list(self.notes),
                "differences": {n: {m: dict(v) for m, v in d.items()} for n, d in self.differences.items()}}


def twin_calibration(rec: Recording, result: Any, *, parameters: ParameterFile, controllers: Sequence[str],
                     logged_controller: str, k: int, seed: int = 0, config: Any = None, solver: str | None = None,
                     w_bar: str = "deployed", t_start_s: float = 0.0, dt_plant: float = 0.01,
                     dt_control: float = 0.1, executor: Any = None, replay: Any = None,
                     water: str = "process", progress: Callable[[float], None] | None = None,
                     plan: TwinPlan | None = None, truths: Any = None) -> TwinCalibration:
    """Calibrate the replay ``result`` of ``rec`` on ``k`` twins (see the module docstring).

    ``replay`` is the pipeline run on the twin logs (the caller's
    :func:`~fieldkit.replay.lockstep.replay_lockstep`: several logs in one lockstep loop, each replayed as
    :func:`~fieldkit.replay.counterfactual.replay_closed_loop` would; passed in so this module stays below
    it); ``progress`` is called with the fraction done (the twins' true runs are the first half, their
    replays the second). ``plan`` and ``truths`` are the twins (:func:`plan_twins`, drawn with these
    arguments) and their true runs when the caller has started them already (a
    :class:`~fieldkit.study.beside.Beside` of :func:`twin_truths` over ``[plan]``, e.g. in another process
    beside the replay of the trial).

    Raises:
        ConfigError: ``k`` outside [2, :data:`MAX_TWINS`].
    """
    if plan is None:
        plan = plan_twins(rec, result.disturbance, parameters=parameters, controllers=controllers,
                          logged_controller=logged_controller, k=k, seed=seed, config=config, solver=solver,
                          dt_plant=dt_plant, dt_control=dt_control, water=water)
    setup, rng = plan.setup, plan.rng
    notes = list(plan.notes)
    if truths is not None:
        [traces] = truths.result()
    else:
        traces = twin_truths(plan, None if progress is None else (lambda f: progress(0.5 * f)))
    twin_parameters = replace(parameters, cov=None, cov_names=())

    def job_for(twin_log: Recording) -> _TwinJob:
        return _TwinJob(replay, twin_log, setup.compared, twin_parameters, logged_controller, config, solver, w_bar,
                        t_start_s, dt_plant, dt_control)

    jobs, truth_runs, left_out = _twin_logs(setup, traces, result, rng, dt_control, job_for)
    notes.extend(left_out)
    predictions = _replay_twins(executor, jobs, progress)
    rows, closures = _error_rows(setup, truth_runs, predictions, t_start_s)
    errors = pd.DataFrame(rows)
    used = int(errors["twin"].nunique()) if len(errors) else 0
    twin_closure = float(np.median(closures)) if closures else float("nan")
    trial_closure = float(result.info.get("closure_error_m", float("nan")))
    ratio = trial_closure / twin_closure if twin_closure > 0 else float("nan")
    kappa = max(1.0, ratio) if math.isfinite(ratio) else 1.0
    differences = {name: _bands(errors, result, name, used, kappa) for name in setup.compared}
    return TwinCalibration(used, errors, differences, ratio, twin_closure, tuple(notes))


def _twin_logs(setup: _TwinSetup, traces: Sequence[Any], result: Any, rng: np.random.Generator, dt_control: float,
               job_for: Callable[[Recording], _TwinJob]) -> tuple[list[_TwinJob], list[tuple], list[str]]:
    """Per twin: its true runs, the log the pipeline replays (with drift and noise) and its replay job.

    Returns the jobs, per job ``(twin, truth runs, twin log, the other controllers' drift)``, and a note per
    twin left out (failed solves in its truth runs).
    """
    from fieldkit.replay.inertial import noise_std
    from fieldkit.replay.logged import failed_solves, shifted
    from fieldkit.sim.loop import build_recording

    names = setup.names
    std = noise_std(setup.tab[list(STATE_COLUMNS)].to_numpy(float))
    slow = _slow_residual(result, setup.tab)
    jobs, truths, notes = [], [], []
    for j in range(len(traces) // len(names)):
        truth = {}
        bad = False
        for i, name in enumerate(names):
            r = build_recording(traces[j * len(names) + i], dt_control, {"controller": name, "source": "twin"},
                                setup.reference)
            truth[name] = r
            bad |= failed_solves(r) > 0
        if bad:
            notes.append(f"twin {j} left out: failed solves in its truth runs")
            continue
        logged = truth[setup.logged]
        tables = {role: df for role, df in logged.tables.items() if role in ("thrust", "reference", "imu")}
        drift = np.roll(slow, int(rng.integers(len(slow))), axis=0)
        tables["state"] = _noisy(_drifted(logged.table("state"), drift), std, rng)
        # the other controllers' logs: the same sensor error (a twin run on the same day) or its own
        drift_b = drift if j % 2 == 0 else np.roll(slow, int(rng.integers(len(slow))), axis=0)
        twin_log = shifted(Recording(tables, {"controller": setup.logged, "source": "twin"}), setup.t0)
        jobs.append(job_for(twin_log))
        truths.append((j, truth, twin_log, drift_b))
    return jobs, truths, notes


def _error_rows(setup: _TwinSetup, truths: list[tuple], predictions: dict[int, tuple[float, dict]],
                t_start_s: float) -> tuple[list[dict[str, Any]], list[float]]:
    """One row per (twin, controller): predicted, true and measured changes [%] and their errors; the closures."""
    from fieldkit.metrics import tracking_metrics
    from fieldkit.replay.logged import shifted

    t0 = setup.t0
    rows, closures = [], []
    for pos, (j, truth, twin_log, drift_b) in enumerate(truths):
        closure, pred = predictions[pos]
        closures.append(closure)
        logged = truth[setup.logged]
        base = tracking_metrics(shifted(logged, t0), t_start_s=t_start_s)
        seen = tracking_metrics(twin_log, t_start_s=t_start_s)  # as the lab's odometry saw it
        for name in setup.compared:
            tm = tracking_metrics(shifted(truth[name], t0), t_start_s=t_start_s)
            b_log = replace_state(truth[name], _drifted(truth[name].table("state"), drift_b))
            tm_seen = tracking_metrics(shifted(b_log, t0), t_start_s=t_start_s)
            true = {"mae_pct": 100 * (tm.mae_m - base.mae_m) / base.mae_m,
                    "effort_pct": 100 * (tm.effort_n - base.effort_n) / base.effort_n}
            measured = {"mae_pct": 100 * (tm_seen.mae_m - seen.mae_m) / seen.mae_m, "effort_pct": true["effort_pct"]}
            d = pred[name]
            rows.append({"twin": j, "controller": name, **{f"{m}_pred": d[m] for m in _METRICS},
                         **{f"{m}_true": true[m] for m in _METRICS},
                         **{f"{m}_measured": measured[m] for m in _METRICS},
                         **{f"{m}_error": d[m] - true[m] for m in _METRICS},
                         **{f"{m}_error_measured": d[m] - measured[m] for m in _METRICS}})
    return rows, closures


def _bands(errors: pd.DataFrame, result: Any, name: str, used: int, kappa: float) -> dict[str, dict[str, Any]]:
    """Per metric of controller ``name``: the replay's change with the t-prediction band of the twins' errors."""
    from scipy.special import stdtrit  # Student t quantile (scipy.stats costs a second to import)

    sub = errors[errors["controller"] == name] if len(errors) else errors
    out: dict[str, dict[str, Any]] = {}
    for m in _METRICS:
        point = float(result.differences[name][m])
        # against the true change (what the boat would have done); the change two logs would show also
        # carries their sensors' error and is kept in ``errors`` for reference, not in the band
        e = sub[f"{m}_error"].to_numpy(float) if len(sub) else np.zeros(0)
        if len(e) < 2:
            out[m] = {"median": point, "band95": [float("nan"), float("nan")], "bias": float("nan"),
                      "spread": float("nan")}
            continue
        bias, spread = float(np.mean(e)), float(np.std(e, ddof=1))
        rms = float(np.sqrt(np.mean(e**2)))  # bias and spread together: a bias is widened over, not subtracted
        dof = max(used - 1, 1)
        half = float(stdtrit(dof, 0.975)) * rms * math.sqrt(1 + 1 / max(used, 1)) * kappa
        centre = point
        out[m] = {"median": centre, "band95": [centre - half, centre + half], "bias": bias, "spread": spread,
                  "kappa": kappa}
    return out
