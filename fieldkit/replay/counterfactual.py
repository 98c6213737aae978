"""Closed-loop counterfactual replay (DESIGN §7): what another controller would have done on the same water.

The disturbance the boat met is reconstructed from the log
(:mod:`fieldkit.replay.reconstruct`), and the run is re-simulated from the
logged initial state under each controller, with that disturbance re-applied
in the body frame of the simulated heading, against the logged reference
(interpolated, held past its end). The controller that actually ran is
replayed the same way: its distance to the logged trajectory, the **closure
error**, says how far to trust the counterfactuals, and the differences
between controllers are taken against this closure run, so the model's own
error cancels as far as it can.

With an ensemble, the whole replay (reconstruction included, since τ̂
depends on the model) is repeated for parameter sets drawn from the
identification's covariance, every run of every member advancing in one
lockstep loop, and each number gets a median and a 95 % band.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from fieldkit.control.registry import batch_controllers
from fieldkit.model.paramfile import ParameterFile
from fieldkit.recording.recording import Recording
from fieldkit.replay.deployed import ObservedBound, build_controller, observed_bound
from fieldkit.replay.lockstep import finish, prepare, replay_lockstep
from fieldkit.replay.logged import failed_solves, logged_controller_name, logged_reference
from fieldkit.replay.pipeline import TrueWater, run_metrics
from fieldkit.replay.result import ReplayResult
from fieldkit.sim.loop import run_closed_loop

__all__ = ["replay_closed_loop", "ObservedBound", "observed_bound", "logged_reference", "logged_controller_name",
           "run_metrics", "failed_solves", "TrueWater", "build_controller"]


def replay_closed_loop(rec: Recording, controllers: Sequence[str] = ("mpc", "mpc-cbf"), *,
                       parameters: ParameterFile | None = None, logged_controller: str | None = None,
                       ensemble: int | None = None, seed: int = 0, disturbance: Any = "reconstructed",
                       window_s: float | tuple[float, float] | None = None, solver: str | None = None, config: Any = None,
                       t_start_s: float = 0.0, dt_plant: float = 0.01, dt_control: float = 0.1,
                       source: str | None = None, progress: Callable[[float], None] | None = None,
                       w_bar: str = "deployed", calibrate: int | None = None, x0: Sequence[float] | None = None,
                       closure_limit_m: float | None = None, scheduler: Any = None,
                       current: str = "estimated") -> ReplayResult:
    """Re-simulate ``rec`` under each controller with the disturbance it met; see the module docstring.

    Args:
        rec: A recording with state, thrust and reference.
        controllers: Registered controller names of the counterfactuals.
        parameters: The parameter file (model, thrust gains, covariance); None = the paper's boat.
        logged_controller: The controller that ran (default: named by the recording's controller info).
        ensemble: Number of parameter sets drawn from the covariance, or None.
        seed: Seed of the ensemble draws and of the calibration twins.
        disturbance: ``"reconstructed"`` (DESIGN §7), ``"zero"`` (still water, for checks), an inertial
            force table (DataFrame with ``X, Y, N`` indexed by the recording's time), or a :class:`TrueWater`.
        window_s: Smoothing window of the reconstruction (default: chosen from the data's noise).
        solver, config: NMPC solver and controller settings file (``[nmpc]``, ``[cbf]``).
        t_start_s: Start of the metrics window, in the recording's time [s]; the closure error too.
        dt_plant, dt_control: Plant step and control period [s].
        source: What to call the recording in the result (default: its path in the metadata).
        progress: Called with the fraction done.
        w_bar: ``"deployed"`` (the CBF's configured robust margin) or ``"observed"`` (fitted to τ̂).
        calibrate: Number of synthetic twins of the trial for the twin-calibrated band
            (:mod:`fieldkit.replay.calibrate`), or None.
        x0: Initial state of every run (default: the first logged state).
        closure_limit_m: Closure error above which differences are *not trustworthy*
            (default :data:`fieldkit.replay.trust.CLOSURE_LIMIT_M`).
        scheduler: An executor (:mod:`fieldkit.study.executor`) the calibration twins run on.
        current: ``"estimated"``: the current is split from τ̂ as a velocity (:mod:`fieldkit.replay.current`)
            and acts through ν_r; ``"lumped"``: the whole τ̂ is applied as a force.

    Raises:
        RecordingError: No thrust, no reference, or no named logged controller.
        ConfigError: Unknown controller, ensemble without covariance or smaller than 1.
    """
    from fieldkit.replay import trust

    setup = prepare(rec, controllers, parameters, logged_controller, ensemble, seed, disturbance, window_s, solver,
                     config, dt_plant, dt_control, w_bar, x0, current)
    plan = truths = None
    if calibrate:  # the twins need the trial's water, not its replay: their true runs can start now, elsewhere
        plan, truths = _twins(rec, setup, calibrate, seed, config, solver, dt_plant, dt_control, scheduler)
    # with a calibration, the replay itself is the first half of the work and the twins the second
    share = 0.5 if calibrate and progress is not None else 1.0
    traces = run_closed_loop(setup.plants, batch_controllers(setup.controllers), setup.water(), setup.reference,
                             setup.start, setup.n, dt_plant=dt_plant, dt_control=dt_control, imu_rate_hz=None,
                             progress=None if progress is None else (lambda f: progress(share * f)))
    result = finish(setup, traces, t_start_s, source)
    calibration = None
    if calibrate:
        calibration = _calibration(rec, result, setup.pfile, setup.names, setup.logged_name, calibrate, seed, config,
                                   solver, w_bar, t_start_s, dt_plant, dt_control, scheduler, progress, plan, truths)
    return trust.with_verdicts(result, calibration, closure_limit_m)


def _calibration(rec: Recording, result: ReplayResult, pfile: ParameterFile, names: tuple[str, ...],
                 logged_name: str, k: int, seed: int, config: Any, solver: str | None, w_bar: str, t_start_s: float,
                 dt_plant: float, dt_control: float, scheduler: Any,
                 progress: Callable[[float], None] | None, plan: Any, truths: Any) -> Any:
    """The twin calibration of ``result`` (the second half of the progress): this very pipeline on ``k`` twins."""
    from fieldkit.replay.calibrate import twin_calibration

    return twin_calibration(rec, result, parameters=pfile, controllers=names, logged_controller=logged_name,
                            k=k, seed=seed, config=config, solver=solver, w_bar=w_bar,
                            t_start_s=t_start_s, dt_plant=dt_plant, dt_control=dt_control,
                            executor=scheduler, replay=replay_lockstep, plan=plan, truths=truths,
                            progress=None if progress is None else (lambda f: progress(0.5 + 0.5 * f)))


def _twins(rec: Recording, setup: Any, k: int, seed: int, config: Any, solver: str | None, dt_plant: float,
           dt_control: float, scheduler: Any) -> tuple[Any, Any]:
    """The calibration's twins (:func:`~fieldkit.replay.twin_truth.plan_twins`) and, when ``scheduler`` runs
    its work in other processes, their true runs started there (else None: they run after the replay)."""
    from fieldkit.replay.twin_truth import plan_twins, twin_truths
    from fieldkit.study.beside import Beside, runs_elsewhere

    plan = plan_twins(rec, setup.tau, parameters=setup.pfile, controllers=setup.names,
                      logged_controller=setup.logged_name, k=k, seed=seed, config=config, solver=solver,
                      dt_plant=dt_plant, dt_control=dt_control)
    return plan, (Beside(scheduler, twin_truths, [plan]) if runs_elsewhere(scheduler) else None)
