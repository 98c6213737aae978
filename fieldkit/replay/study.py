"""The paper's study reproduced: the single disturbed run and the sweep, next to the paper's numbers.

:func:`reproduce` runs the paper scenario once per controller (seed fixed,
scale 1, 100 s) and stores every run as a recording under ``DIR/single/``,
runs the sweep (:mod:`fieldkit.replay.sweep`, 50 scales 0.7–2.5) under
``DIR/sweep/`` and writes ``DIR/result.json`` (kind ``"reproduce"``) with a
table of paper number against fieldkit's (DESIGN §6). The scenario is the
paper's as specified, not tuned to the paper's results: the table is what
fieldkit gets. The stiff NMPC and the acceleration-weighted filter are extra
rows (the paper has no numbers for them); they tell whether the filter beats
simply weighting position harder.

The sweep folder resumes like any sweep; the single runs are cheap and
rerun; ``result.json`` is written last, so an interrupted reproduction keeps
the previous table until a new one is complete.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from fieldkit.errors import ConfigError
from fieldkit.replay.executor import Executor, InProcessExecutor
from fieldkit.replay.sweep import (
    DEFAULT_CONTROLLERS,
    DEFAULT_SCALES,
    SweepSpec,
    SweepTask,
    parse_controllers,
    parse_scales,
    run_sweep,
)

__all__ = ["PAPER", "SINGLE_SEED", "QUICK_SCALES", "reproduce", "paper_table", "format_table"]

#: The paper's simulation numbers (DESIGN §6): single run and sweep averages.
PAPER: dict[str, float] = {"single_mae_mpc": 0.27, "single_mae_cbf": 0.20, "single_mae_change": -25.9,
                           "single_effort_mpc": 48.81, "single_effort_cbf": 54.41, "single_effort_change": 11.48,
                           "sweep_mae_change": -17.82, "sweep_effort_change": 7.78}
#: The seed of the single run.
SINGLE_SEED = 0
#: The sweep of ``quick=True``: 6 scales instead of 50 (same range, same run length).
QUICK_SCALES = "0.7:2.5:6"

_LABEL = {"mpc": "MPC", "mpc-cbf": "MPC-CBF", "mpc-stiff": "stiff NMPC", "mpc-cbf-weighted": "weighted CBF",
          "baseline": "PD baseline"}


def _single_run(task: SweepTask) -> tuple[dict[str, Any], dict[str, Any], tuple[Any, ...]]:
    """Tables, metadata and findings of one single-run task (worker function; a Recording's read-only
    mappings do not pickle, so its parts cross the process boundary)."""
    from fieldkit.replay.sweep import task_controller
    from fieldkit.sim import get_scenario, simulate

    scenario = get_scenario(task.scenario, task.scale)
    rec = simulate(task_controller(task, scenario), scenario, duration_s=task.duration_s, seed=task.seed,
                   params=task.params)
    return dict(rec.tables), dict(rec.meta), tuple(rec.findings)


def _neg(value: float | None) -> float | None:
    return None if value is None else -value


def _change(new: float | None, old: float | None) -> float | None:
    if new is None or old is None or old == 0:
        return None
    return 100.0 * (new - old) / old


def paper_table(single: dict[str, dict[str, Any]], sweep_summary: dict[str, Any]) -> list[dict[str, Any]]:
    """Rows ``{quantity, paper, fieldkit, unit}``: single-run metrics and sweep means against the paper.

    Changes are signed (negative MAE change = closer tracking), as the paper
    prints them; controllers missing from ``single`` or the sweep give ``None``.
    """
    def metric(name: str, key: str) -> float | None:
        return single.get(name, {}).get(key)

    samples = next((m.get("samples") for m in single.values()), None)
    effort_unit = f"N ({samples} samples)" if samples else "N"
    rows: list[tuple[str, float | None, float | None, str]] = [
        ("single run: MAE, MPC", PAPER["single_mae_mpc"], metric("mpc", "mae_m"), "m"),
        ("single run: MAE, MPC-CBF", PAPER["single_mae_cbf"], metric("mpc-cbf", "mae_m"), "m"),
        ("single run: MAE change, MPC-CBF vs MPC", PAPER["single_mae_change"],
         _change(metric("mpc-cbf", "mae_m"), metric("mpc", "mae_m")), "%"),
        ("single run: effort, MPC", PAPER["single_effort_mpc"], metric("mpc", "effort_n"), effort_unit),
        ("single run: effort, MPC-CBF", PAPER["single_effort_cbf"], metric("mpc-cbf", "effort_n"), effort_unit),
        ("single run: effort change, MPC-CBF vs MPC", PAPER["single_effort_change"],
         _change(metric("mpc-cbf", "effort_n"), metric("mpc", "effort_n")), "%"),
    ]
    reduction = sweep_summary.get("mean_mae_reduction_pct")
    trend = sweep_summary.get("trend") or {}
    rows += [
        ("sweep: mean MAE change, MPC-CBF vs MPC", PAPER["sweep_mae_change"],
         _neg(reduction), "%"),
        ("sweep: mean effort change, MPC-CBF vs MPC", PAPER["sweep_effort_change"],
         sweep_summary.get("mean_effort_increase_pct"), "%"),
        ("sweep: fraction of points where MPC-CBF has the lower MAE", None,
         sweep_summary.get("fraction_cbf_better"), "1"),
        ("sweep: Spearman rho of the MAE reduction vs scale", None, trend.get("spearman_rho"), "1"),
        ("sweep: p-value of that rho", None, trend.get("spearman_p"), "1"),
        ("sweep: slope of the MAE reduction vs scale", None, trend.get("slope_pct_per_scale"), "% per unit scale"),
        ("sweep: MAE change at the smallest scale", None, _neg(trend.get("at_smallest_scale_pct")), "%"),
        ("sweep: MAE change at the largest scale", None, _neg(trend.get("at_largest_scale_pct")), "%"),
        ("sweep: largest MAE reduction over the scales", None, trend.get("largest_pct"), "%"),
        ("sweep: scale of the largest MAE reduction", None, trend.get("scale_of_largest"), "1"),
    ]
    for name in single:
        if name in ("mpc", "mpc-cbf"):
            continue
        label = _LABEL.get(name, name)
        rows += [(f"single run: MAE, {label}", None, metric(name, "mae_m"), "m"),
                 (f"single run: effort, {label}", None, metric(name, "effort_n"), effort_unit),
                 (f"single run: MAE change, {label} vs MPC", None,
                  _change(metric(name, "mae_m"), metric("mpc", "mae_m")), "%")]
    for name, stats in (sweep_summary.get("versus_baseline") or {}).items():
        if name == "mpc-cbf":
            continue
        label = _LABEL.get(name, name)
        red = stats.get("mean_mae_reduction_pct")
        rows += [(f"sweep: mean MAE change, {label} vs MPC", None, _neg(red), "%"),
                 (f"sweep: mean effort change, {label} vs MPC", None, stats.get("mean_effort_increase_pct"), "%")]
    return [{"quantity": q, "paper": p, "fieldkit": f, "unit": u} for q, p, f, u in rows]


def reproduce(out_dir: str | Path, executor: Executor | None = None, *, quick: bool = False,
              seed: int = SINGLE_SEED, controllers: Sequence[str] = DEFAULT_CONTROLLERS,
              scales: str | Sequence[float] | None = None, duration_s: float | None = None,
              progress: Callable[[float], None] | None = None) -> dict[str, Any]:
    """Run the paper's single run and sweep into ``out_dir``; returns what ``result.json`` holds.

    ``quick`` sweeps 6 scales instead of 50 (same range and run length), for a
    first look; ``scales`` and ``duration_s`` override the paper's sweep and run
    length (then the table no longer compares like with like). ``progress``
    receives the fraction of runs done.
    """
    from fieldkit.io.owner import check_folder
    from fieldkit.io.store import mark_folder, save_recording, write_result
    from fieldkit.metrics import controller_summary, tracking_metrics

    out_dir = Path(out_dir)
    check_folder(out_dir, "reproduce")  # new, empty, or an earlier reproduction fieldkit wrote, holding nothing else
    if (out_dir / "sweep").is_dir():
        check_folder(out_dir / "sweep", "sweep")
    if scales is None:
        scales = QUICK_SCALES if quick else DEFAULT_SCALES
    spec = SweepSpec(scales=parse_scales(scales), seeds=(seed,), controllers=parse_controllers(controllers),
                     duration_s=duration_s)
    singles = [SweepTask(spec.scenario, 1.0, seed, name, float(spec.duration_s or 0.0), spec.params)
               for name in spec.controllers]
    total = len(singles) + len(spec.tasks())
    try:
        (out_dir / "single").mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"cannot create {out_dir / 'single'}: {err.strerror or err}") from None
    mark_folder(out_dir, "reproduce")
    executor = executor or InProcessExecutor()
    single: dict[str, dict[str, Any]] = {}
    from fieldkit.io.recording import Recording

    for i, (tables, meta, findings) in executor.map_unordered(_single_run, singles):
        name = singles[i].controller
        rec = Recording(tables, meta, findings)
        save_recording(rec, out_dir / "single" / name)
        single[name] = {k: v for k, v in tracking_metrics(rec).to_dict().items() if k != "t_start_s"}
        single[name]["relaxed_steps"] = int(controller_summary(rec).get("relaxed_steps", 0))
        if progress is not None:
            progress(len(single) / total)
    single = {name: single[name] for name in spec.controllers}

    def sweep_progress(fraction: float) -> None:
        if progress is not None:
            progress((len(singles) + fraction * (total - len(singles))) / total)

    sweep = run_sweep(spec, out_dir / "sweep", executor, sweep_progress)
    result = {"single": single, "single_settings": {"scenario": spec.scenario, "scale": 1.0, "seed": seed,
                                                     "duration_s": spec.duration_s},
              "sweep": sweep["summary"], "sweep_settings": {k: sweep[k] for k in
                                                            ("scales", "seeds", "controllers", "duration_s",
                                                             "scenario")},
              "table": paper_table(single, sweep["summary"]), "quick": quick}
    write_result(out_dir, "reproduce", result)
    return result


def _fmt(value: Any, unit: str) -> str:
    if value is None:
        return "—"
    if unit.startswith("%"):
        return f"{value:+.2f}"
    return f"{value:.2f}" if abs(value) >= 10 else f"{value:.3f}"


def format_table(result: dict[str, Any]) -> str:
    """The reproduction's table as aligned text (quantity, paper, fieldkit, unit)."""
    rows = result["table"]
    width = max(len(r["quantity"]) for r in rows)
    lines = [f"{'quantity':{width}s}  {'paper':>8s}  {'fieldkit':>9s}  unit"]
    for r in rows:
        paper, ours = _fmt(r["paper"], r["unit"]), _fmt(r["fieldkit"], r["unit"])
        lines.append(f"{r['quantity']:{width}s}  {paper:>8s}  {ours:>9s}  {r['unit']}")
    s = result["sweep_settings"]
    lines.append(f"sweep: {len(s['scales'])} scales {min(s['scales']):g}–{max(s['scales']):g} × seeds "
                 f"{s['seeds']} × {', '.join(s['controllers'])}, {s['duration_s']:g} s runs; single run: "
                 f"scale 1, seed {result['single_settings']['seed']}")
    return "\n".join(lines)
