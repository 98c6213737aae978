"""A sweep's task (:class:`SweepTask`, one closed-loop run) and its stored task file, checked before it is trusted.

A resumed sweep reads ``DIR/tasks/<task id>.parquet`` instead of running the
task again, so a task file decides a row of the result. A file another run,
a disk error or a person has changed must not: :func:`read_task_file` accepts
a file only if it holds one row, of the right columns and types, for exactly
this task (id, controller, scale, seed and settings) with plausible metrics
(MAE and effort finite and positive, step counts consistent; an error row
has no metrics). Anything else is *rejected with its reason*: the sweep runs
that task again and replaces the file, and says so (``rejected_task_files``
in ``result.json``, a warning line on the terminal). A file written with
other settings (an older sweep) is simply stale and rerun, as before.

The ``tasks/`` folder itself must be a real folder inside ``--out``: a
symbolic link there would send every write elsewhere, so it is refused.
"""

from __future__ import annotations

import json
import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fieldkit.errors import ConfigError, RecordingError
from fieldkit.model.params import VesselParams

__all__ = ["SweepTask", "TASK_FORMAT", "SEEDING", "TASKS_DIR", "task_file", "tasks_dir", "read_task_file",
           "final_rows", "MAX_MAE_M", "MAX_EFFORT_N"]

#: Bump when a task's result would change for the same settings (2: an independent realisation per
#: (scale, seed) instead of one seed's noise at every scale).
TASK_FORMAT = 2
#: How a task's disturbance seed is made (part of a stored task's settings).
SEEDING = "SeedSequence([seed, round(scale / 1e-6)]) -> 63-bit seed"

#: The folder of task files inside a sweep's ``--out``.
TASKS_DIR = "tasks"
#: Largest believable position MAE of a run [m] and effort [N] (a boat of a few metres, a day at most).
MAX_MAE_M = 1e6
MAX_EFFORT_N = 1e12
_INT_KEYS = ("seed", "relaxed_steps", "steps")


@dataclass(frozen=True)
class SweepTask:
    """One closed-loop run of the sweep (picklable: it crosses process and machine boundaries)."""

    scenario: str
    scale: float
    seed: int
    controller: str
    duration_s: float
    params: VesselParams = field(default_factory=VesselParams)
    t_start_s: float = 0.0

    @property
    def task_id(self) -> str:
        """File-name-safe, unique within a sweep: ``mpc-cbf_scale1.03878_seed0``."""
        return f"{self.controller}_scale{self.scale:.6g}_seed{self.seed}"

    @property
    def disturbance_seed(self) -> int:
        """The seed of this task's water: independent per (scale, seed), shared by the controllers."""
        from fieldkit.sim import realisation_seed

        return realisation_seed(self.seed, self.scale)

    @property
    def settings(self) -> str:
        """Everything besides the id that decides the result; a stored result with other settings is stale."""
        return json.dumps({"format": TASK_FORMAT, "scenario": self.scenario, "duration_s": self.duration_s,
                           "t_start_s": self.t_start_s, "params": self.params.as_dict(), "seeding": SEEDING,
                           "disturbance_seed": self.disturbance_seed}, sort_keys=True)


def tasks_dir(out_dir: Path) -> Path:
    """``out_dir/tasks``, created if absent; a symbolic link or a file there is refused.

    Raises:
        ConfigError: ``tasks`` is a link (writes would leave ``out_dir``) or not a folder, or cannot be made.
    """
    folder = out_dir / TASKS_DIR
    if folder.is_symlink():
        raise ConfigError(f"{folder} is a symbolic link; a sweep writes its task files only inside {out_dir} "
                          "(remove the link or choose another output folder)")
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"{folder} exists and is not a folder; remove it or choose another output folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"cannot create {folder}: {err.strerror or err}") from None
    return folder


def task_file(out_dir: Path, task: SweepTask) -> Path:
    """Where ``task``'s row is stored."""
    return out_dir / TASKS_DIR / f"{task.task_id}.parquet"


def _number(value: Any) -> float | None:
    """``value`` as a float if it is a real number (not a bool, not a string), else None."""
    if isinstance(value, (bool, str)) or not isinstance(value, numbers.Real):
        return None
    try:
        return float(value)
    except (OverflowError, ValueError):
        return None


def _integer(value: Any) -> int | None:
    if isinstance(value, (bool, str)) or not isinstance(value, numbers.Integral):
        v = _number(value)
        return int(v) if v is not None and math.isfinite(v) and v == int(v) else None
    return int(value)


def _check(values: dict[str, Any], task: SweepTask) -> tuple[dict[str, Any] | None, str | None]:
    """The row of ``values`` for ``task``, or ``(None, reason)``."""
    if values.get("task_id") != task.task_id:
        return None, f"it is the file of task {str(values.get('task_id'))[:60]!r}"
    if values.get("controller") != task.controller:
        return None, f"its controller is {str(values.get('controller'))[:40]!r}, not {task.controller!r}"
    scale, seed = _number(values.get("scale")), _integer(values.get("seed"))
    if scale != task.scale:
        return None, f"its scale is {values.get('scale')!r}, not {task.scale:g}"
    if seed != task.seed:
        return None, f"its seed is {values.get('seed')!r}, not {task.seed}"
    if _integer(values.get("disturbance_seed")) != task.disturbance_seed:
        return None, f"its disturbance seed is {values.get('disturbance_seed')!r}, not {task.disturbance_seed}"
    error = values.get("error")
    if error is not None and not (isinstance(error, str) or (isinstance(error, float) and math.isnan(error))):
        return None, f"its error is a {type(error).__name__}, not text"
    error = error if isinstance(error, str) else None
    mae, effort = _number(values.get("mae_m")), _number(values.get("effort_n"))
    relaxed, steps = _integer(values.get("relaxed_steps")), _integer(values.get("steps"))
    if mae is None or effort is None or relaxed is None or steps is None:
        bad = next(k for k, v in (("mae_m", mae), ("effort_n", effort), ("relaxed_steps", relaxed),
                                  ("steps", steps)) if v is None)
        return None, f"its {bad} is {repr(values.get(bad))[:40]}, not a number"
    if error is None:
        if not (0 < mae <= MAX_MAE_M):
            return None, f"its MAE {mae!r} m is not a positive finite number up to {MAX_MAE_M:g} m"
        if not (0 < effort <= MAX_EFFORT_N):
            return None, f"its effort {effort!r} N is not a positive finite number up to {MAX_EFFORT_N:g} N"
        if not (1 <= steps and 0 <= relaxed <= steps):
            return None, f"its step counts ({relaxed} relaxed of {steps}) are inconsistent"
    elif not (math.isnan(mae) and math.isnan(effort)):
        return None, "it records an error and metrics at once"
    return {"scale": task.scale, "seed": task.seed, "disturbance_seed": task.disturbance_seed,
            "controller": task.controller, "mae_m": mae, "effort_n": effort, "relaxed_steps": relaxed, "steps": steps,
            "error": error}, None


def _python_values(values: Mapping[str, Any], na: object = None) -> dict[str, Any]:
    """NumPy scalars as Python numbers and ``na`` (pandas' NA, when given) as None: what :func:`_check` reads."""
    return {k: (None if na is not None and v is na else v.item() if hasattr(v, "item") else v)
            for k, v in values.items()}


def read_task_file(path: Path, task: SweepTask) -> tuple[dict[str, Any] | None, str | None]:
    """``(row, None)`` for a valid stored result of ``task``; ``(None, None)`` when there is none or it is stale
    (other settings); ``(None, reason)`` when the file is damaged or tampered with (the task is rerun)."""
    import pandas as pd

    from fieldkit.inputs import parquet_rows

    if path.is_symlink():
        return None, "it is a symbolic link"
    if not path.exists():
        return None, None
    try:
        rows, _ = parquet_rows(path, "task file")
        if rows != 1:
            return None, f"it holds {rows} rows instead of one"
        df = pd.read_parquet(path)
    except RecordingError as err:
        return None, "it " + str(err).replace(f"task file {path} ", "", 1)  # "it claims 3e8 rows ..."
    except (OSError, ValueError, TypeError) as err:
        return None, f"it is not a readable parquet file ({str(err).splitlines()[0][:80]})"
    missing = [k for k in ("task_id", "settings", "scale", "seed", "disturbance_seed", "controller", "mae_m", "effort_n",
                           "relaxed_steps", "steps", "error") if k not in df.columns]
    if missing:
        return None, f"it lacks the column(s) {', '.join(missing)}"
    values = _python_values({k: df[k].iloc[0] for k in df.columns}, na=pd.NA)
    if values["settings"] != task.settings:
        return None, None  # written with other settings: stale, not damaged
    return _check(values, task)


def final_rows(tasks: Sequence[SweepTask], stored: Sequence[dict[str, Any] | None],
               written: Mapping[str, dict[str, Any]]) -> tuple[list[dict[str, Any] | None], list[dict[str, str]]]:
    """Every task's row for the summary, and the rejected ones ``{"task_id", "reason"}``.

    A task found finished keeps the row read from its file at the start (``stored``); a task run now takes the
    row it just wrote (``written``, by task id), checked as :func:`read_task_file` checks a file, so the same
    row comes out without reading every file back (a parquet file keeps float64 and int64 exactly).
    """
    rows: list[dict[str, Any] | None] = []
    rejected = []
    for task, row in zip(tasks, stored):
        if task.task_id in written:
            row, reason = _check({**_python_values(written[task.task_id]), "task_id": task.task_id}, task)
            if reason is not None:
                rejected.append({"task_id": task.task_id, "reason": reason})
        rows.append(row)
    return rows, rejected
