"""Each run's counterfactual of the other controller, paired with the closure replay of the one that flew.

Adjusting for the water by a regression on one number (the disturbance level)
compares runs that met *different* water: two runs of equal level still differ
in what their water demanded (its direction against the path, its gusts), and
with a few dozen runs that difference does not average out. On the 48-run
synthetic campaign the water-adjusted effort interval missed the true effect
even with the generated water's true scale in place of the level and the
simulation's own metrics in place of the logged ones (scripts/bench_catalog.py).

The counterfactual replay (:func:`fieldkit.replay.counterfactual.replay_closed_loop`,
DESIGN §7) flies the other controller on each run's own reconstructed water,
and with it the controller that flew (the closure replay), with the same model.
For every run that logged thrust, the paired difference B − A is the replay
of B minus the replay of A, one of them the closure replay (t ≥ 15 s, the
paper's field window): issue 18's counterfactual "vs", water and model the
same on both sides, so the model's closure error cancels. The estimate is the
mean of the paired differences over runs, its 95 % interval a Student t with
n − 1 degrees of freedom from their scatter
(:func:`fieldkit.catalog.campaign.paired_difference`). The same pairing with
the observed metric of the controller that flew in place of its closure
replay (observed vs replay) is kept beside it; each of its pairs carries the
run's closure error.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fieldkit.catalog.measure import FIELD_WINDOW_S
from fieldkit.errors import FieldkitError

__all__ = ["CounterfactualTask", "replay_other", "replay_counterfactuals"]

_METRICS = {"mae_field_m": "mae_m", "effort_field_n": "effort_n"}


@dataclass(frozen=True)
class CounterfactualTask:
    """One run to replay: its import folder, the controller that flew and the one to fly instead."""

    run_id: str
    import_dir: str
    flown: str
    other: str


def replay_other(task: CounterfactualTask) -> dict[str, Any]:
    """The other controller's field-window metrics on the run's water, and the closure run's (a plain dict).

    Never raises for a run that cannot be replayed: its ``error`` says why.
    """
    from fieldkit.replay.counterfactual import replay_closed_loop
    from fieldkit.report.recording_report import read_import_dir

    out: dict[str, Any] = {"run_id": task.run_id, "flown": task.flown, "other": task.other, "error": None}
    try:
        rec, _ = read_import_dir(Path(task.import_dir))
        res = replay_closed_loop(rec, (task.other,), logged_controller=task.flown, t_start_s=FIELD_WINDOW_S)
    except (FieldkitError, ValueError, np.linalg.LinAlgError) as err:
        out["error"] = " ".join(str(err).split()) or type(err).__name__
        return out
    for key, metric in _METRICS.items():
        out[key] = _finite(res.metrics[task.other].get(metric))
        out[f"closure_{key}"] = _finite(res.metrics["closure"].get(metric))
    return out


def _finite(value: Any) -> float | None:
    return float(value) if value is not None and math.isfinite(float(value)) else None


def replay_counterfactuals(runs: Sequence[Mapping[str, Any]], controllers: tuple[str, str], catalog: str | Path, *,
                           workers: int | None = 1, scheduler: str | None = None) -> list[dict[str, Any]]:
    """Replay the other controller of every run in ``runs`` (comparison rows) that logged thrust, in parallel."""
    from fieldkit.catalog.db import run_folder
    from fieldkit.study.executor import make_executor

    tasks = []
    for r in runs:
        folder = run_folder(Path(catalog), r.get("import_dir"))
        if folder is None or r.get("effort_field_n") is None or r.get("controller") not in controllers:
            continue  # no thrust logged: no water to replay on
        other = controllers[1] if r["controller"] == controllers[0] else controllers[0]
        tasks.append(CounterfactualTask(str(r["run_id"]), str(folder), str(r["controller"]), other))
    if not tasks:
        return []
    out: list[dict[str, Any] | None] = [None] * len(tasks)
    with make_executor(workers, scheduler) as ex:
        for i, row in ex.map_unordered(replay_other, tasks):
            out[i] = row
    return [r for r in out if r is not None]
