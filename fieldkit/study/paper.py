"""The paper's study reproduced: the single disturbed run and the sweep, next to the paper's numbers.

:func:`reproduce` runs the paper scenario per controller at scale 1 for
``seeds`` seeds (default 5: seeds ``seed … seed + 4``, each its own water)
and stores the first seed's runs as recordings under ``DIR/single/``; runs
the sweep (:mod:`fieldkit.study.sweep`: 10 scales 0.7–2.5 × the same seeds,
every (scale, seed) an independent realisation) under ``DIR/sweep/``; and
writes ``DIR/result.json`` (kind ``"reproduce"``) with a table of paper
number against fieldkit's (DESIGN §6). Every figure of the table is given
with its spread over the seeds (``min``, ``max``, ``n``): a single run and
one seed's sweep are each one realisation of the water, and a figure that
moves by more than its difference from the paper between seeds says so.
The sweep's "lower MAE in k of n" comes with the sign test over the n
independent pairs. The scenario is the paper's as specified, not tuned to the
paper's results: the table is what fieldkit gets. The stiff NMPC and the
acceleration-weighted filter are extra rows (the paper has no numbers for
them); they tell whether the filter beats simply weighting position harder.

Why 10 scales and not the paper's 50: 50 scales × 5 seeds × 4 controllers
would be 1000 runs; 10 × 5 keeps the 200 runs (and the time) of the former
one-seed sweep, with 50 independent pairs instead of one realisation.

The sweep folder resumes like any sweep; the single runs are cheap and
rerun; ``result.json`` is written last, so an interrupted reproduction keeps
the previous table until a new one is complete.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from fieldkit.control.registry import check_controller_names
from fieldkit.errors import ConfigError
from fieldkit.study.executor import Executor, InProcessExecutor
from fieldkit.study.sweep import (
    DEFAULT_CONTROLLERS,
    SweepSpec,
    SweepTask,
    parse_scales,
    run_sweep,
)

__all__ = ["PAPER", "SINGLE_SEED", "SEEDS", "SCALES", "QUICK_SCALES", "reproduce", "paper_table", "format_table"]

#: The paper's simulation numbers (DESIGN §6): single run and sweep averages.
PAPER: dict[str, float] = {"single_mae_mpc": 0.27, "single_mae_cbf": 0.20, "single_mae_change": -25.9,
                           "single_effort_mpc": 48.81, "single_effort_cbf": 54.41, "single_effort_change": 11.48,
                           "sweep_mae_change": -17.82, "sweep_effort_change": 7.78}
#: The first seed of the single runs and of the sweep.
SINGLE_SEED = 0
#: Seeds of the single runs and of the sweep (``SINGLE_SEED … SINGLE_SEED + SEEDS − 1``).
SEEDS = 5
#: The sweep's scales: 10 from 0.7 to 2.5 (× SEEDS seeds: 50 independent pairs).
SCALES = "0.7:2.5:10"
#: The sweep of ``quick=True``: 3 scales (same range, same run length, same seeds).
QUICK_SCALES = "0.7:2.5:3"

_LABEL = {"mpc": "MPC", "mpc-cbf": "MPC-CBF", "mpc-stiff": "stiff NMPC", "mpc-cbf-weighted": "weighted CBF",
          "baseline": "PD baseline"}


def _single_run(task: SweepTask) -> tuple[dict[str, Any], dict[str, Any], tuple[Any, ...]]:
    """Tables, metadata and findings of one single-run task (worker function; a Recording's read-only
    mappings do not pickle, so its parts cross the process boundary)."""
    from fieldkit.sim import get_scenario, simulate
    from fieldkit.study.sweep import task_controller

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


Row = tuple[str, float | None, float | None, str, dict[str, Any] | None]


def _spread_of(values: Sequence[float | None]) -> dict[str, Any]:
    from fieldkit.study.sweep_summary import spread

    return spread([v for v in values if v is not None])


def paper_table(single: dict[str, dict[str, Any]], sweep_summary: dict[str, Any],
                single_seeds: dict[str, list[dict[str, Any]]] | None = None) -> list[dict[str, Any]]:
    """Rows ``{quantity, paper, fieldkit, unit, min, max, n}``: the single runs and the sweep against the paper.

    A single-run figure is the mean over the seeds of ``single_seeds``
    ({controller: [{seed, mae_m, effort_n}, …]}; the one run of ``single``
    when not given), a change the mean of the per-seed (paired) changes;
    ``min``/``max`` are their range over the ``n`` seeds. A sweep figure is
    the value over all pairs, ``min``/``max`` its range over the seeds' own
    sweeps (``sweep_summary["seed_spread"]``). Changes are signed (negative
    MAE change = closer tracking), as the paper prints them; missing
    controllers give ``None``.
    """
    if single_seeds is None:
        single_seeds = {name: [{"seed": None, "mae_m": m.get("mae_m"), "effort_n": m.get("effort_n")}]
                        for name, m in single.items()}
    runs = _SingleRuns(single_seeds)
    samples = next((m.get("samples") for m in single.values()), None)
    effort_unit = f"N ({samples} samples)" if samples else "N"
    rows = (_single_rows(runs, effort_unit) + _sweep_rows(sweep_summary)
            + _baseline_rows(list(single), sweep_summary, runs, effort_unit))
    out = []
    for quantity, paper, value, unit, sp in rows:
        if value is None and sp is not None and quantity.startswith("single run"):
            value = sp["mean"]
        many = sp is not None and sp.get("n", 0) >= 2
        out.append({"quantity": quantity, "paper": paper, "fieldkit": value, "unit": unit,
                    "min": sp["min"] if many and sp else None, "max": sp["max"] if many and sp else None,
                    "n": int(sp["n"]) if sp and sp.get("n") else None})
    return out


class _SingleRuns:
    """The single runs per controller and seed: a metric's spread over the seeds, and its paired change vs MPC."""

    def __init__(self, single_seeds: dict[str, list[dict[str, Any]]]) -> None:
        self.runs = single_seeds
        self.by_seed = {name: {r["seed"]: r for r in runs} for name, runs in single_seeds.items()}

    def metric(self, name: str, key: str) -> dict[str, Any] | None:
        runs = self.runs.get(name)
        return _spread_of([r.get(key) for r in runs]) if runs else None

    def change(self, name: str, key: str) -> dict[str, Any] | None:
        mine, base = self.by_seed.get(name), self.by_seed.get("mpc")
        if not mine or not base:
            return None
        return _spread_of([_change(r.get(key), base[k].get(key)) for k, r in mine.items() if k in base])


def _over_seeds(stats: dict[str, Any], key: str, negate: bool = False) -> dict[str, Any] | None:
    """The spread of ``key`` over the seeds' own sweeps (negated: a reduction shown as a change)."""
    sp = stats.get(key)
    if not sp or not sp.get("n"):
        return None
    if negate:
        return {"n": sp["n"], "mean": sp["mean"], "min": -sp["max"], "max": -sp["min"]}
    return sp


def _single_rows(runs: _SingleRuns, effort_unit: str) -> list[Row]:
    """The paper's single-run figures: MAE and effort of MPC and MPC-CBF, and their changes."""
    return [
        ("single run: MAE, MPC", PAPER["single_mae_mpc"], None, "m", runs.metric("mpc", "mae_m")),
        ("single run: MAE, MPC-CBF", PAPER["single_mae_cbf"], None, "m", runs.metric("mpc-cbf", "mae_m")),
        ("single run: MAE change, MPC-CBF vs MPC", PAPER["single_mae_change"], None, "%",
         runs.change("mpc-cbf", "mae_m")),
        ("single run: effort, MPC", PAPER["single_effort_mpc"], None, effort_unit, runs.metric("mpc", "effort_n")),
        ("single run: effort, MPC-CBF", PAPER["single_effort_cbf"], None, effort_unit,
         runs.metric("mpc-cbf", "effort_n")),
        ("single run: effort change, MPC-CBF vs MPC", PAPER["single_effort_change"], None, "%",
         runs.change("mpc-cbf", "effort_n")),
    ]


def _sweep_rows(sweep_summary: dict[str, Any]) -> list[Row]:
    """The sweep's figures: the paper's two means, their intervals, the sign test and the trend over the scale."""
    seeds = sweep_summary.get("seed_spread") or {}
    reduction = sweep_summary.get("mean_mae_reduction_pct")
    trend = sweep_summary.get("trend") or {}
    pairs, better = sweep_summary.get("pairs"), sweep_summary.get("better")
    ci = (sweep_summary.get("mae_reduction") or {}).get("ci95") or [None, None]
    return [
        ("sweep: mean MAE change, MPC-CBF vs MPC", PAPER["sweep_mae_change"], _neg(reduction), "%",
         _over_seeds(seeds, "mean_mae_reduction_pct", negate=True)),
        ("sweep: 95 % interval of that mean over the pairs, low", None, _neg(ci[1]), "%", None),
        ("sweep: 95 % interval of that mean over the pairs, high", None, _neg(ci[0]), "%", None),
        ("sweep: mean effort change, MPC-CBF vs MPC", PAPER["sweep_effort_change"],
         sweep_summary.get("mean_effort_increase_pct"), "%", _over_seeds(seeds, "mean_effort_increase_pct")),
        ("sweep: fraction of points where MPC-CBF has the lower MAE", None,
         sweep_summary.get("fraction_cbf_better"), "1", _over_seeds(seeds, "fraction_better")),
        ("sweep: independent (scale, seed) pairs where MPC-CBF has the lower MAE", None,
         None if better is None else float(better), f"of {pairs} pairs", None),
        ("sweep: sign-test p-value of that count", None, sweep_summary.get("sign_test_p"), "1", None),
        ("sweep: Spearman rho of the MAE reduction vs scale (means per scale)", None, trend.get("spearman_rho"),
         f"1 ({trend.get('scales')} scales)",
         _over_seeds(seeds, "spearman_rho")),
        ("sweep: p-value of that rho", None, trend.get("spearman_p"), "1", None),
        ("sweep: Spearman rho over every independent pair", None, trend.get("pairs_spearman_rho"),
         f"1 ({trend.get('pairs')} pairs)", None),
        ("sweep: p-value of that rho over every pair", None, trend.get("pairs_spearman_p"), "1", None),
        ("sweep: slope of the MAE reduction vs scale", None, trend.get("slope_pct_per_scale"), "% per unit scale",
         _over_seeds(seeds, "slope_pct_per_scale")),
        ("sweep: MAE change at the smallest scale", None, _neg(trend.get("at_smallest_scale_pct")), "%", None),
        ("sweep: MAE change at the largest scale", None, _neg(trend.get("at_largest_scale_pct")), "%", None),
        ("sweep: largest MAE reduction over the scales", None, trend.get("largest_pct"), "%", None),
        ("sweep: scale of the largest MAE reduction", None, trend.get("scale_of_largest"), "1", None),
    ]


def _baseline_rows(names: list[str], sweep_summary: dict[str, Any], runs: _SingleRuns,
                   effort_unit: str) -> list[Row]:
    """The honest baselines beyond the paper's pair (stiff NMPC, weighted filter): single runs, then the sweep."""
    rows: list[Row] = []
    for name in names:
        if name in ("mpc", "mpc-cbf"):
            continue
        label = _LABEL.get(name, name)
        rows += [(f"single run: MAE, {label}", None, None, "m", runs.metric(name, "mae_m")),
                 (f"single run: effort, {label}", None, None, effort_unit, runs.metric(name, "effort_n")),
                 (f"single run: MAE change, {label} vs MPC", None, None, "%", runs.change(name, "mae_m"))]
    for name, stats in (sweep_summary.get("versus_baseline") or {}).items():
        if name == "mpc-cbf":
            continue
        label = _LABEL.get(name, name)
        red = stats.get("mean_mae_reduction_pct")
        per_seed = stats.get("seed_spread") or {}
        rows += [(f"sweep: mean MAE change, {label} vs MPC", None, _neg(red), "%",
                  _over_seeds(per_seed, "mean_mae_reduction_pct", True)),
                 (f"sweep: mean effort change, {label} vs MPC", None, stats.get("mean_effort_increase_pct"), "%",
                  _over_seeds(per_seed, "mean_effort_increase_pct", False))]
    return rows


def reproduce(out_dir: str | Path, executor: Executor | None = None, *, quick: bool = False,
              seed: int = SINGLE_SEED, seeds: int = SEEDS, controllers: Sequence[str] = DEFAULT_CONTROLLERS,
              scales: str | Sequence[float] | None = None, duration_s: float | None = None,
              progress: Callable[[float], None] | None = None) -> dict[str, Any]:
    """Run the paper's single runs and sweep into ``out_dir``; returns what ``result.json`` holds.

    The single runs and the sweep use the ``seeds`` seeds ``seed … seed + seeds − 1``
    (a single run at seed k is ``fieldkit simulate --seed k``; the sweep draws
    its own water per (scale, seed)). ``quick`` sweeps 3 scales instead of 10
    (same range, run length and seeds), for a first look; ``scales`` and
    ``duration_s`` override the sweep and run length (then the table no longer
    compares like with like). ``progress`` receives the fraction of runs done.

    Keys of the result: ``single`` (full metrics of the first seed's run per
    controller, stored under ``single/``), ``single_seeds`` (MAE, effort and
    relaxed steps of every seed's run), ``single_settings``, ``sweep`` (the
    summary, :func:`fieldkit.study.sweep_summary.summarize`),
    ``sweep_settings``, ``table`` (:func:`paper_table`) and ``quick``.
    """
    from fieldkit.atomic.owner import check_folder
    from fieldkit.atomic.store import mark_folder
    from fieldkit.metrics import controller_summary, tracking_metrics
    from fieldkit.recording.store import save_recording
    from fieldkit.results.types import ReproduceSummary

    out_dir = Path(out_dir)
    check_folder(out_dir, "reproduce")  # new, empty, or an earlier reproduction fieldkit wrote, holding nothing else
    if (out_dir / "sweep").is_dir():
        check_folder(out_dir / "sweep", "sweep")
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ConfigError(f"the number of seeds must be an integer of at least 1, got {seeds!r}")
    if scales is None:
        scales = QUICK_SCALES if quick else SCALES
    seed_list = tuple(range(seed, seed + seeds))
    spec = SweepSpec(scales=parse_scales(scales), seeds=seed_list, controllers=check_controller_names(controllers),
                     duration_s=duration_s)
    singles = [SweepTask(spec.scenario, 1.0, k, name, float(spec.duration_s or 0.0), spec.params)
               for k in seed_list for name in spec.controllers]
    total = len(singles) + len(spec.tasks())
    try:
        (out_dir / "single").mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"cannot create {out_dir / 'single'}: {err.strerror or err}") from None
    mark_folder(out_dir, "reproduce")
    executor = executor or InProcessExecutor()
    single: dict[str, dict[str, Any]] = {}
    per_seed: dict[tuple[str, int], dict[str, Any]] = {}
    from fieldkit.recording.recording import Recording

    for i, (tables, meta, findings) in executor.map_unordered(_single_run, singles):
        task = singles[i]
        rec = Recording(tables, meta, findings)
        metrics = tracking_metrics(rec)
        relaxed = int(controller_summary(rec).get("relaxed_steps", 0))
        per_seed[(task.controller, task.seed)] = {"seed": task.seed, "mae_m": metrics.mae_m,
                                                  "effort_n": metrics.effort_n, "relaxed_steps": relaxed}
        if task.seed == seed:
            save_recording(rec, out_dir / "single" / task.controller)
            single[task.controller] = {k: v for k, v in metrics.to_dict().items() if k != "t_start_s"}
            single[task.controller]["relaxed_steps"] = relaxed
        if progress is not None:
            progress(len(per_seed) / total)
    single = {name: single[name] for name in spec.controllers}
    single_seeds = {name: [per_seed[(name, k)] for k in seed_list] for name in spec.controllers}

    def sweep_progress(fraction: float) -> None:
        if progress is not None:
            progress((len(singles) + fraction * (total - len(singles))) / total)

    sweep = run_sweep(spec, out_dir / "sweep", executor, sweep_progress)
    result = {"single": single, "single_seeds": single_seeds,
              "single_settings": {"scenario": spec.scenario, "scale": 1.0, "seed": seed, "seeds": list(seed_list),
                                  "duration_s": spec.duration_s},
              "sweep": sweep["summary"], "sweep_settings": {k: sweep[k] for k in
                                                            ("scales", "seeds", "controllers", "duration_s",
                                                             "scenario")},
              "table": paper_table(single, sweep["summary"], single_seeds), "quick": quick}
    ReproduceSummary.from_dict(result).save(out_dir)
    return result


def _fmt(value: Any, unit: str, quantity: str = "") -> str:
    if value is None:
        return "—"
    if "p-value" in quantity:
        return f"{value:.2g}"
    if unit.startswith("of "):
        return f"{value:.0f}"
    if unit.startswith("%"):
        return f"{value:+.2f}"
    return f"{value:.2f}" if abs(value) >= 10 else f"{value:.3f}"


def format_table(result: dict[str, Any]) -> str:
    """The reproduction's table as aligned text (quantity, paper, fieldkit, unit)."""
    rows = result["table"]
    width = max(len(r["quantity"]) for r in rows)
    lines = [f"{'quantity':{width}s}  {'paper':>8s}  {'fieldkit':>9s}  {'over seeds (min … max)':>22s}  unit"]
    for r in rows:
        paper, ours = _fmt(r["paper"], r["unit"]), _fmt(r["fieldkit"], r["unit"], r["quantity"])
        low, high = r.get("min"), r.get("max")
        span = "" if low is None or high is None else \
            f"{_fmt(low, r['unit'], r['quantity'])} … {_fmt(high, r['unit'], r['quantity'])}"
        lines.append(f"{r['quantity']:{width}s}  {paper:>8s}  {ours:>9s}  {span:>22s}  {r['unit']}")
    s = result["sweep_settings"]
    single = result["single_settings"]
    lines.append(f"sweep: {len(s['scales'])} scales {min(s['scales']):g}–{max(s['scales']):g} × seeds "
                 f"{s['seeds']} (an independent realisation per scale and seed) × {', '.join(s['controllers'])}, "
                 f"{s['duration_s']:g} s runs; single runs: scale 1, seeds {single['seeds'] if 'seeds' in single else [single['seed']]} "
                 "(fieldkit: the mean over the seeds)")
    return "\n".join(lines)
