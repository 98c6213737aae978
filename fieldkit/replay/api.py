"""One entry point for both replay modes, from a recording or a path."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fieldkit.errors import ConfigError
from fieldkit.recording.recording import Recording
from fieldkit.replay.result import ReplayResult
from fieldkit.validate import MAX_DURATION_S, check_number, check_seed

if TYPE_CHECKING:
    from fieldkit.model.paramfile import ParameterFile

__all__ = ["replay", "MODES", "MAX_ENSEMBLE"]

MODES: tuple[str, ...] = ("closed-loop", "open-loop")
#: Largest ensemble: every member is a full replay of every controller.
MAX_ENSEMBLE = 10_000


def replay(source: Recording | str | Path, controllers: Sequence[str] = ("mpc", "mpc-cbf"), *,
           mode: str = "closed-loop", params: str | Path | None = None, ensemble: int | None = None,
           logged_controller: str | None = None, seed: int = 0, solver: str | None = None, config: Any = None,
           t_start_s: float = 0.0, progress: Callable[[float], None] | None = None, calibrate: int | None = None,
           w_bar: str = "deployed", current: str = "estimated", workers: int | None = None,
           scheduler: str | None = None, executor: Any = None) -> ReplayResult:
    """Replay a logged run under ``controllers``.

    Args:
        source: A :class:`Recording`, a ``fieldkit import`` folder, or a path opened with
            :func:`fieldkit.io.open_recording`.
        controllers: Registered controller names.
        mode: ``"closed-loop"`` (counterfactual re-simulation) or ``"open-loop"``
            (commands at the logged states against the logged commands).
        params: Parameter file (``[vessel]``, ``[sysid]`` thrust gains and covariance); None = the paper's boat.
        ensemble: Closed loop: number of parameter sets drawn from the file's covariance.
        logged_controller: The controller that ran (default: from the recording's controller info).
        seed: Seed of the ensemble draws.
        solver, config: NMPC solver and settings file.
        t_start_s: Start of the metrics window [s] (the closure error too).
        progress: Called with the fraction done.
        calibrate: Closed loop: number of synthetic twins of the twin-calibrated band
            (:mod:`fieldkit.replay.calibrate`), or None.
        w_bar: A CBF's robust margin: ``"deployed"`` (its settings) or ``"observed"`` (fitted to the water).
        current: ``"estimated"`` (split off τ̂ and applied as a velocity) or ``"lumped"`` (τ̂ as a force).
        workers, scheduler: Where a calibration runs: ``workers`` local processes, this one included (with 2
            or more, the twins' true runs run in a helper process while this one replays the trial, and the
            twins' replays are split between them), or a Dask scheduler (its workers beside this process).
        executor: An executor already started (:mod:`fieldkit.study.executor`) for the calibration instead of
            ``workers`` and ``scheduler``; the caller closes it.
    """
    names = _checked_options(mode, controllers, ensemble, calibrate, w_bar, seed, t_start_s)
    pfile = _parameter_file(params, ensemble, seed)
    source, name = _opened(source)
    if mode == "open-loop":
        from fieldkit.replay.openloop import replay_open_loop

        return replay_open_loop(source, names, parameters=pfile, logged_controller=logged_controller,
                                solver=solver, config=config, t_start_s=t_start_s, source=name, progress=progress,
                                w_bar=w_bar)
    from fieldkit.replay.counterfactual import replay_closed_loop

    if not calibrate or (workers in (None, 1) and not scheduler) or executor is not None:
        return replay_closed_loop(source, names, parameters=pfile, logged_controller=logged_controller,
                                  ensemble=ensemble, seed=seed, solver=solver, config=config, t_start_s=t_start_s,
                                  source=name, progress=progress, calibrate=calibrate, w_bar=w_bar, current=current,
                                  scheduler=executor)
    from fieldkit.study.executor import ProcessPoolExecutor, make_executor

    # the helpers of this process: workers - 1 local processes, or the Dask scheduler's workers
    helpers = make_executor(workers, scheduler) if scheduler else ProcessPoolExecutor(int(workers or 2) - 1)
    with helpers as executor:
        return replay_closed_loop(source, names, parameters=pfile, logged_controller=logged_controller,
                                  ensemble=ensemble, seed=seed, solver=solver, config=config, t_start_s=t_start_s,
                                  source=name, progress=progress, calibrate=calibrate, w_bar=w_bar, current=current,
                                  scheduler=executor)


def _checked_options(mode: str, controllers: Sequence[str], ensemble: int | None, calibrate: int | None,
                     w_bar: str, seed: int, t_start_s: float) -> tuple[str, ...]:
    """The checked controller names, after the mode and every option that does not need a file is checked."""
    from fieldkit.control.registry import check_controller_names

    if mode not in MODES:
        raise ConfigError(f"unknown replay mode {mode!r}; choose one of: {', '.join(MODES)}")
    names = check_controller_names(controllers)
    if ensemble is not None and mode != "closed-loop":
        raise ConfigError("an ensemble needs the closed-loop mode")
    if calibrate is not None and mode != "closed-loop":
        raise ConfigError("a twin calibration needs the closed-loop mode")
    from fieldkit.replay.deployed import W_BAR_MODES

    if w_bar not in W_BAR_MODES:
        raise ConfigError(f"unknown --w-bar {w_bar!r}; choose one of: {', '.join(W_BAR_MODES)}")
    if ensemble is not None and (isinstance(ensemble, bool) or not isinstance(ensemble, int)
                                 or not 1 <= ensemble <= MAX_ENSEMBLE):
        raise ConfigError(f"an ensemble needs at least 1 and at most {MAX_ENSEMBLE} members, got {ensemble!r}")
    check_seed(seed)
    check_number("the start of the metrics window", t_start_s, 0.0, MAX_DURATION_S, "s")
    return names


def _parameter_file(params: str | Path | None, ensemble: int | None, seed: int) -> ParameterFile | None:
    """The parameter file (None = the paper's boat); with an ensemble, one that can be drawn from."""
    from fieldkit.model.paramfile import load_parameter_file

    pfile = load_parameter_file(params) if params is not None else None
    if ensemble is not None:
        from fieldkit.replay.ensemble import draw_parameter_sets

        if pfile is None:
            raise ConfigError("an ensemble draws parameter sets from an identification's covariance, and the "
                              "paper's parameters have no covariance: give the parameter file an identification wrote")
        draw_parameter_sets(pfile, 1, seed)  # fail before any work
    return pfile


def _opened(source: Recording | str | Path) -> tuple[Recording, str | None]:
    """The recording of ``source`` and the name the result gives it (None for a recording passed in)."""
    if isinstance(source, Recording):
        return source, None
    from fieldkit.io.export import is_import_dir, read_import

    if is_import_dir(source):  # an import folder, as identify and report accept it
        return read_import(source)[0], str(source)
    from fieldkit.io import open_recording

    return open_recording(source), str(source)
