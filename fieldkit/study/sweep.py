"""The paper's sweep: disturbance scale × seed × controller, one independent task each, resumable.

A task is (scenario, scale, seed, controller): a closed-loop run of the
registered controller on the scenario at that scale, scored with
:func:`fieldkit.metrics.tracking_metrics`. Every (scale, seed) pair draws its
own, independent disturbance realisation: its seed is
:func:`fieldkit.sim.realisation_seed` ``(seed, scale)`` (numpy's
``SeedSequence`` of the pair), so two scales do not see one noise sequence
scaled up, and the pairs of a sweep are independent samples (the summary's
counts and p-values rest on that). Every controller at one (scale, seed) meets
the same water (a paired comparison), and a row, which stores that
``disturbance_seed``, is reproduced exactly by
``fieldkit simulate --scenario S --disturbance-scale X --seed <disturbance_seed> --controller C``.
CBF controllers get the robust margin w̄ of the scale being run
(:func:`fieldkit.sim.bounds.disturbance_bound`).

Results are written per task, ``DIR/tasks/<task id>.parquet`` (one row,
written atomically), as they come back from the executor; a rerun skips every
task whose file holds a result of the same settings (the seeding included:
task files of the earlier, shared-noise sweeps are recomputed), so an
interrupted sweep resumes where it stopped. Tasks run together in groups (a
lockstep batch of plants); groups are always cut the same way from the whole
task list, so a resumed sweep returns the very numbers of an uninterrupted one. ``DIR/result.json`` (kind ``"sweep"``) gathers the
rows from those files and the summary of :func:`summarize`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fieldkit.control.registry import check_controller_names
from fieldkit.errors import ConfigError, ControllerError, SimulationError
from fieldkit.model.params import VesselParams
from fieldkit.study.executor import Executor, ExecutorError, InProcessExecutor
from fieldkit.study.sweep_summary import summarize
from fieldkit.study.sweep_tasks import SEEDING, SweepTask

__all__ = ["SweepSpec", "SweepTask", "DEFAULT_CONTROLLERS", "DEFAULT_SCALES", "ROW_KEYS", "parse_scales",
           "parse_seeds", "SEEDING", "task_controller", "run_group", "warm_code_cache", "run_sweep",
           "read_rows", "summarize"]

#: The paper's pair plus the two honest baselines (stiff NMPC, acceleration-weighted filter).
DEFAULT_CONTROLLERS: tuple[str, ...] = ("mpc", "mpc-cbf", "mpc-stiff", "mpc-cbf-weighted")
#: The paper's sweep: 50 scale factors from 0.7 to 2.5.
DEFAULT_SCALES = "0.7:2.5:50"
#: Keys of a result row (``result.json`` ``rows`` and the task files).
ROW_KEYS: tuple[str, ...] = ("scale", "seed", "disturbance_seed", "controller", "mae_m", "effort_n",
                             "relaxed_steps", "steps", "error")
#: Largest number of tasks run as one work item (one executor call, one lockstep batch of plants and
#: controllers).
MAX_GROUP = 32
#: A sweep is cut into about this many work items (more when the groups would exceed MAX_GROUP), so that two
#: to four workers stay busy; with the water and plants compiled (sim/interval.py) a group's fixed cost per
#: step is small, and groups of 50 gain only ~13 % CPU over 25 (docs/benchmarks-2026-12-21-h20s.md): the
#: paper sweep's 100 tasks stay 4 items of 25.
TARGET_GROUPS = 4
#: Most scale factors, seeds and tasks one sweep may have: checked before any list of them is built.
MAX_SCALES = 10_000
MAX_SEEDS = 10_000
MAX_TASKS = 100_000

#: Control period of every sweep run [s] (the simulator's default, as in the paper).
_DT_CONTROL_S = 0.1


def parse_scales(text: str | Sequence[float]) -> tuple[float, ...]:
    """Scale factors from ``"start:stop:count"`` (inclusive, evenly spaced), ``"a,b,c"`` or a number."""
    if not isinstance(text, str):
        values = [float(v) for v in text]
    elif ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise ConfigError(f"scale range {text!r} must be start:stop:count, e.g. 0.7:2.5:50")
        try:
            start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
        except ValueError:
            raise ConfigError(f"scale range {text!r} must be start:stop:count with numbers, "
                              "e.g. 0.7:2.5:50") from None
        if count < 1:
            raise ConfigError(f"scale range {text!r} is empty: the count must be at least 1")
        if count > MAX_SCALES:
            raise ConfigError(f"scale range {text!r} asks for {count} scales; a sweep has at most {MAX_SCALES}")
        if count == 1 and start != stop:
            raise ConfigError(f"scale range {text!r} has one point but start != stop; use {start:g}:{start:g}:1 "
                              f"or a single number")
        values = [start + (stop - start) * i / (count - 1) for i in range(count)] if count > 1 else [start]
    else:
        try:
            values = [float(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise ConfigError(f"scales {text!r} must be start:stop:count or a comma-separated list of numbers") \
                from None
    if not values:
        raise ConfigError(f"no scale factors in {text!r}")
    if len(values) > MAX_SCALES:
        raise ConfigError(f"{len(values)} scale factors given; a sweep has at most {MAX_SCALES}")
    bad = [v for v in values if not math.isfinite(v) or v < 0]
    if bad:
        raise ConfigError(f"scale factors must be finite numbers >= 0, got {bad[0]}")
    from fieldkit.validate import MAX_DISTURBANCE_SCALE

    big = [v for v in values if v > MAX_DISTURBANCE_SCALE]
    if big:
        raise ConfigError(f"scale factors must lie in [0, {MAX_DISTURBANCE_SCALE:g}] (the paper's river is 1), "
                          f"got {big[0]:g}")
    return tuple(round(v, 12) for v in values)


def parse_seeds(text: str | int | Sequence[int]) -> tuple[int, ...]:
    """Seeds from a count ``K`` (seeds 0..K-1) or a comma-separated list ``"3,5,8"``."""
    if isinstance(text, int):
        text = str(text)
    if not isinstance(text, str):
        return tuple(int(s) for s in text)
    try:
        if "," in text:
            seeds = tuple(int(s) for s in text.split(",") if s.strip())
        else:
            count = int(text)
            if count < 1:
                raise ConfigError(f"the number of seeds must be at least 1, got {count}")
            if count > MAX_SEEDS:
                raise ConfigError(f"{count} seeds asked for; a sweep has at most {MAX_SEEDS}")
            seeds = tuple(range(count))
    except ValueError:
        raise ConfigError(f"seeds {text!r} must be a count K (seeds 0..K-1) or a list such as 3,5,8") from None
    if not seeds or any(s < 0 for s in seeds):
        raise ConfigError(f"seeds must be integers >= 0, got {text!r}")
    if len(seeds) > MAX_SEEDS:
        raise ConfigError(f"{len(seeds)} seeds given; a sweep has at most {MAX_SEEDS}")
    from fieldkit.validate import check_seed

    return tuple(check_seed(s) for s in seeds)


@dataclass(frozen=True)
class SweepSpec:
    """What to sweep: every scale × seed × controller is one task.

    Attributes:
        scales: Disturbance scale factors (text such as ``"0.7:2.5:50"`` is parsed by :func:`parse_scales`).
        seeds: Disturbance seeds (a count ``K`` means 0..K-1, see :func:`parse_seeds`).
        controllers: Registered controller names (:func:`fieldkit.control.registry.check_controller_names`).
        scenario: A tracking scenario (``"paper"``, ``"calm"``).
        duration_s: Run length; ``None`` is the scenario's (the paper's 100 s).
        params: Vessel parameters of plant and controllers.
        t_start_s: Metrics window start: MAE and effort over t ≥ t_start_s.
    """

    scales: tuple[float, ...]
    seeds: tuple[int, ...] = (0,)
    controllers: tuple[str, ...] = DEFAULT_CONTROLLERS
    scenario: str = "paper"
    duration_s: float | None = None
    params: VesselParams = field(default_factory=VesselParams)
    t_start_s: float = 0.0

    def __post_init__(self) -> None:
        from fieldkit.sim.scenarios import get_scenario

        object.__setattr__(self, "scales", parse_scales(self.scales))
        object.__setattr__(self, "seeds", parse_seeds(self.seeds))
        object.__setattr__(self, "controllers", check_controller_names(self.controllers))
        count = len(self.scales) * len(self.seeds) * len(self.controllers)
        if count > MAX_TASKS:
            raise ConfigError(f"the sweep has {len(self.scales)} scales x {len(self.seeds)} seeds x "
                              f"{len(self.controllers)} controllers = {count} tasks; at most {MAX_TASKS} are allowed")
        scenario = get_scenario(self.scenario)
        if scenario.excitation:
            raise ConfigError(f"scenario {self.scenario!r} is an open-loop excitation; a sweep compares "
                              "controllers on a tracking scenario such as 'paper'")
        duration = scenario.duration_s if self.duration_s is None else float(self.duration_s)
        if not math.isfinite(duration) or duration <= 0:
            raise ConfigError(f"the run length must be a positive number of seconds, got {self.duration_s}")
        object.__setattr__(self, "duration_s", duration)
        if not math.isfinite(self.t_start_s) or not 0 <= self.t_start_s < duration:
            raise ConfigError(f"the metrics window start must lie in [0, {duration:g}) s, got {self.t_start_s}")
        scored = int(round(duration / _DT_CONTROL_S)) - math.ceil(self.t_start_s / _DT_CONTROL_S - 1e-9)
        if scored < 2:  # the metrics need two states in the window: refuse before any run, not after the first
            raise ConfigError(f"a {duration:g} s run scored from t ≥ {self.t_start_s:g} s holds {max(scored, 0)} "
                              f"control step(s) of {_DT_CONTROL_S:g} s in its window, and the metrics need two: "
                              f"give a run length of at least {self.t_start_s + 2 * _DT_CONTROL_S:g} s")
        ids = [t.task_id for t in self.tasks()]
        if len(set(ids)) != len(ids):
            raise ConfigError("two scale factors agree to 6 significant digits; give distinct scales")

    def tasks(self) -> list[SweepTask]:
        """Every task, ordered by scale, seed, controller."""
        return [SweepTask(self.scenario, scale, seed, name, float(self.duration_s or 0.0), self.params,
                          self.t_start_s)
                for scale in self.scales for seed in self.seeds for name in self.controllers]


def _groups(tasks: Sequence[SweepTask], max_group: int = MAX_GROUP) -> list[tuple[SweepTask, ...]]:
    """Consecutive tasks of the whole list in chunks of equal size (at most ``max_group``).

    The size depends only on the number of tasks, never on the workers, so a
    task is always batched in the same company (a lockstep batch rounds alike)
    whatever the executor.
    """
    size = max(1, min(max_group, math.ceil(len(tasks) / TARGET_GROUPS)))
    return [tuple(tasks[i:i + size]) for i in range(0, len(tasks), size)]


def task_controller(task: SweepTask, scenario: Any) -> Any:
    """The registered controller of ``task``; CBF filters get the robust margin of ``scenario``'s scale."""
    from fieldkit.sim import scenario_controller

    return scenario_controller(task.controller, task.params, scenario)


def _simulate_tasks(tasks: Sequence[SweepTask], batch: bool = True, plant_code: str = "auto") -> list[Any]:
    """The recordings of ``tasks`` (one scenario, run length and parameter set; any scales), in order.

    All runs advance in lockstep (:func:`fieldkit.sim.simulate_many`: the
    plants and disturbances of the group stepped together as arrays, and with
    ``batch`` the controllers of one kind too, one compiled call per step; the
    same rows to rounding, ``batch=False`` is the per-run reference; ``plant_code="numpy"`` the plants'
    reference path, :func:`fieldkit.sim.loop.run_closed_loop`).
    """
    from fieldkit.sim import get_scenario, simulate_many

    first = tasks[0]
    scenarios = [get_scenario(t.scenario, t.scale) for t in tasks]
    controllers = [task_controller(t, sc) for t, sc in zip(tasks, scenarios)]
    return simulate_many(controllers, scenarios, [t.disturbance_seed for t in tasks], params=first.params,
                         duration_s=first.duration_s, imu_rate_hz=None, batch=batch,
                         plant_code=plant_code)


def run_group(tasks: Sequence[SweepTask]) -> list[dict[str, Any]]:
    """Run tasks that share one scenario, run length and parameters; one result row per task, in order.

    This is the worker function of the executor (:func:`_simulate_tasks` runs
    the group). A run that diverges becomes a row with its ``error`` and no
    metrics, not a failed sweep: when a group fails, its tasks are rerun one
    by one so only the failing ones carry the error.
    """
    from fieldkit.atomic.store import _failpoint

    _failpoint("sweep.group_started")  # the stress and kill tests stop workers here (FIELDKIT_FAILPOINT)
    if not tasks:
        return []
    first = tasks[0]
    key = (first.scenario, first.duration_s, first.params, first.t_start_s)
    if any((t.scenario, t.duration_s, t.params, t.t_start_s) != key for t in tasks):
        raise ConfigError("a task group must share scenario, run length, parameters and metrics window")
    try:
        recs = _simulate_tasks(tasks)
    except (SimulationError, ControllerError) as err:
        if len(tasks) == 1:
            return [_row(first, None, str(err))]
        return [run_group([t])[0] for t in tasks]
    return [_row(t, rec) for t, rec in zip(tasks, recs)]


def _row(task: SweepTask, rec: Any, error: str | None = None) -> dict[str, Any]:
    from fieldkit.metrics import controller_summary, tracking_metrics

    row: dict[str, Any] = {"scale": task.scale, "seed": task.seed, "disturbance_seed": task.disturbance_seed,
                           "controller": task.controller,
                           "mae_m": math.nan, "effort_n": math.nan, "relaxed_steps": 0, "steps": 0,
                           "error": error}
    if rec is not None:
        metrics = tracking_metrics(rec, t_start_s=task.t_start_s)
        row.update(mae_m=metrics.mae_m, effort_n=metrics.effort_n,
                   relaxed_steps=int(controller_summary(rec).get("relaxed_steps", 0)),
                   steps=len(rec.table("controller")))
    return row


def _task_file(out_dir: Path, task: SweepTask) -> Path:
    from fieldkit.study.sweep_tasks import task_file

    return task_file(out_dir, task)


def _store_row(out_dir: Path, task: SweepTask, row: dict[str, Any]) -> None:
    import pandas as pd

    from fieldkit.atomic.store import atomic_parquet

    df = pd.DataFrame([{**row, "task_id": task.task_id, "settings": task.settings}])
    df["error"] = df["error"].astype("string")
    atomic_parquet(df, _task_file(out_dir, task))


def read_rows(spec: SweepSpec, out_dir: str | Path) -> list[dict[str, Any] | None]:
    """The stored row of every task of ``spec`` (``None`` where a task has not finished or its file is bad)."""
    return _checked_rows(spec, Path(out_dir))[0]


def _checked_rows(spec: SweepSpec, out_dir: Path) -> tuple[list[dict[str, Any] | None], list[dict[str, str]]]:
    """The stored rows (see :func:`read_rows`) and the rejected task files ``{"task_id", "reason"}``."""
    from fieldkit.study.sweep_tasks import read_task_file

    rows: list[dict[str, Any] | None] = []
    rejected = []
    for t in spec.tasks():
        row, reason = read_task_file(_task_file(out_dir, t), t)
        rows.append(row)
        if reason is not None:
            rejected.append({"task_id": t.task_id, "reason": reason})
    return rows, rejected


def warm_code_cache(tasks: Sequence[SweepTask]) -> None:
    """Build each controller (alone and as a batch) and the plant's library once here, so workers load
    compiled code instead of compiling it in parallel."""
    from contextlib import suppress

    import numpy as np

    from fieldkit.control.registry import batch_controllers
    from fieldkit.errors import CompileError
    from fieldkit.sim import get_scenario
    from fieldkit.sim.interval import interval_library

    with suppress(CompileError):  # without a compiler the plants run on numpy
        interval_library()

    seen = set()
    for task in tasks:
        if task.controller in seen:
            continue
        seen.add(task.controller)
        scenario = get_scenario(task.scenario, task.scale)
        task_controller(task, scenario).step(0.0, list(scenario.x0), scenario.reference)
        pair = batch_controllers([task_controller(task, scenario) for _ in range(2)])
        pair.reset()
        pair.step_batch(0.0, np.tile(np.asarray(scenario.x0, float), (2, 1)), scenario.reference)


def run_sweep(spec: SweepSpec, out_dir: str | Path, executor: Executor | None = None,
              progress: Callable[[float], None] | None = None) -> dict[str, Any]:
    """Run every unfinished task of ``spec`` into ``out_dir`` and write ``out_dir/result.json``.

    Returns the summary written to ``result.json`` (without ``kind``):
    ``rows``, ``summary`` (:func:`summarize`), ``scales``, ``seeds``,
    ``controllers``, ``duration_s``, ``scenario``, ``t_start_s``, ``params``,
    ``tasks`` (total) and ``resumed`` (tasks found finished).
    """
    from fieldkit.atomic.owner import check_folder
    from fieldkit.atomic.store import mark_folder
    from fieldkit.results.types import SweepSummary

    out_dir = Path(out_dir)
    check_folder(out_dir, "sweep")  # new, empty, or an earlier sweep fieldkit wrote (resumed), holding nothing else
    from fieldkit.study.sweep_tasks import final_rows, tasks_dir

    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"cannot create {out_dir}: {err.strerror or err}") from None
    tasks_dir(out_dir)  # a real folder inside out_dir, never a link elsewhere
    mark_folder(out_dir, "sweep")
    tasks = spec.tasks()
    stored, rejected = _checked_rows(spec, out_dir)  # a damaged or tampered task file is rerun, with its reason
    todo = [t for t, row in zip(tasks, stored) if row is None]
    done, written = len(tasks) - len(todo), {}
    if progress is not None:
        progress(done / len(tasks))
    if todo:
        executor = executor or InProcessExecutor()
        warm_code_cache(todo)
        # Groups are cut from the whole task list, never from what is left, so a task is always run in the
        # same company (a lockstep batch rounds alike); a group with any unfinished task runs whole and stores
        # what was missing.
        missing = {t.task_id for t in todo}
        groups = [g for g in _groups(tasks) if any(t.task_id in missing for t in g)]
        try:
            for i, rows in executor.map_unordered(run_group, groups):
                for task, row in zip(groups[i], rows):
                    if task.task_id in missing:
                        _store_row(out_dir, task, row)
                        written[task.task_id] = row
                        done += 1
                if progress is not None:
                    progress(done / len(tasks))
        except ExecutorError as err:
            raise ExecutorError(f"{err}; the {done} finished run(s) are stored in {out_dir / 'tasks'}: run the "
                                "same sweep again to resume") from None
    final, still_bad = final_rows(tasks, stored, written)  # the rows read at the start and those just written
    if still_bad:
        raise SimulationError(f"the task file of {still_bad[0]['task_id']} is still unusable after rerunning it: "
                              f"{still_bad[0]['reason']}")
    unstored = [t.task_id for t, row in zip(tasks, final) if row is None]
    if unstored:
        raise SimulationError(f"{len(unstored)} task(s) of the sweep have no stored result (first: {unstored[0]})")
    rows = [row for row in final if row is not None]
    summary = {"rows": rows, "summary": summarize(rows), "scales": list(spec.scales), "seeds": list(spec.seeds),
               "controllers": list(spec.controllers), "duration_s": spec.duration_s, "scenario": spec.scenario,
               "t_start_s": spec.t_start_s, "params": spec.params.as_dict(), "tasks": len(tasks),
               "resumed": len(tasks) - len(todo), "rejected_task_files": rejected}
    SweepSummary.from_dict(summary).save(out_dir)
    return summary
