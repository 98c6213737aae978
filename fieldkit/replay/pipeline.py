"""The pieces of the closed-loop replay (:mod:`fieldkit.replay.counterfactual`): the checks of its options, the
reconstructions per member, the runs' water, the runs as recordings and the summary with its bands.

Below :mod:`fieldkit.replay.lockstep` (one replay's set-up and finish, several replays in one loop) and
:mod:`fieldkit.replay.counterfactual` (the public entry).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from fieldkit.control.registry import check_controller_names
from fieldkit.errors import ConfigError
from fieldkit.metrics import controller_summary, tracking_metrics
from fieldkit.model.paramfile import ParameterFile
from fieldkit.recording.recording import STATE_COLUMNS, Recording
from fieldkit.replay.current import current_summary as _current_summary
from fieldkit.replay.current import with_current as _with_current
from fieldkit.replay.deployed import ObservedBound
from fieldkit.replay.ensemble import Member, band
from fieldkit.replay.logged import failed_solves, logged_controller_name, shifted
from fieldkit.replay.reconstruct import disturbance_rms_error, reconstruct_disturbance
from fieldkit.replay.result import ReplayResult
from fieldkit.sim.loop import GeneratedDisturbance, Plant, TableDisturbance, build_recording

__all__ = ["TrueWater", "run_metrics", "source_name"]


@dataclass(frozen=True)
class TrueWater:
    """The seeded disturbance process of a simulated trial (waves, wind, current), for twin checks.

    Given as ``disturbance`` to :func:`replay_closed_loop`, every run meets
    this very water (the current as a velocity), so with the true parameters a
    replay equals ``simulate`` of the other controller: the pipeline's own error.
    """

    scenario: Any
    seed: int


def run_metrics(rec: Recording, t_start_s: float) -> dict[str, Any]:
    """Tracking metrics as ``fieldkit simulate`` reports them, relaxed CBF steps where known, failed solves."""
    m = tracking_metrics(rec, t_start_s=t_start_s).to_dict()
    m.pop("t_start_s")
    if rec.has("controller") and "relaxed" in rec.table("controller").columns:
        m["relaxed_steps"] = controller_summary(rec)["relaxed_steps"]
    m["failed_solves"] = failed_solves(rec)
    m["solver_failed"] = m["failed_solves"] > 0
    return m


def _pct(a: float, b: float) -> float:
    return 100.0 * (a - b) / b if b else float("nan")


def _checked_names(rec: Recording, controllers: Sequence[str], logged_controller: str | None, current: str,
                   disturbance: Any) -> tuple[tuple[str, ...], str]:
    """The counterfactual controllers and the logged one, each checked, and the water and current choices checked."""
    from fieldkit.control.registry import CONTROLLER_NAMES

    names = check_controller_names(controllers)
    logged_name = logged_controller_name(rec, logged_controller)
    if logged_name not in CONTROLLER_NAMES:
        raise ConfigError(f"the logged controller {logged_name!r} is not one fieldkit can replay; name the "
                          "registered controller closest to it as the logged controller "
                          f"({', '.join(CONTROLLER_NAMES)})")
    if current not in ("estimated", "lumped"):
        raise ConfigError(f"current must be 'estimated' or 'lumped', got {current!r}")
    if not (isinstance(disturbance, (pd.DataFrame, TrueWater)) or
            (isinstance(disturbance, str) and disturbance in ("reconstructed", "zero"))):
        raise ConfigError(f"disturbance must be 'reconstructed', 'zero', a force table or TrueWater, got {disturbance!r}")
    return names, logged_name


def _reconstructions(rec: Recording, pfile: ParameterFile, members: list[Member], window_s: Any,
                     tab: pd.DataFrame) -> list[pd.DataFrame]:
    """τ̂ per member; the nominal model chooses the window (from the data's noise), every ensemble member uses it."""
    taus = [reconstruct_disturbance(rec, pfile.params, pfile.thrust_gains, window_s=window_s, table=tab)]
    window = taus[0].attrs["window_s"]
    taus += [reconstruct_disturbance(rec, m.params, m.thrust_gains, window_s=window, table=tab) for m in members[1:]]
    return taus


def _run_water(disturbance: Any, taus: list[pd.DataFrame], members: list[Member], rec: Recording, tab: pd.DataFrame,
               per_member: int, current: str, dt_plant: float, plant_steps: int) -> tuple[Any, pd.DataFrame]:
    """The disturbance every run meets (a seeded process or the reconstructed tables) and the nominal τ̂."""
    n_runs = len(members) * per_member
    if isinstance(disturbance, TrueWater):
        process = disturbance.scenario.disturbance(int(disturbance.seed) if n_runs == 1 else
                                                   [int(disturbance.seed)] * n_runs)
        return GeneratedDisturbance(process), taus[0]
    forces, currents, tau = _water(disturbance, taus, members, rec, tab, per_member, current)
    return _table_source(tab, forces, currents, dt_plant, plant_steps), tau


def _table_source(tab: pd.DataFrame, forces: np.ndarray, currents: np.ndarray | None, dt_plant: float,
                  plant_steps: int) -> TableDisturbance:
    """The runs' water tables ``(runs, samples, 3)`` (and currents) on the log's times as a disturbance source."""
    one = len(forces) == 1
    t_tab = tab.index.to_numpy(float) - float(tab.index[0])
    return TableDisturbance(t_tab, forces[0] if one else forces, dt_plant, plant_steps,
                            None if currents is None else (currents[0] if one else currents))


def _member_runs(traces: Sequence[Any], plants: list[Plant], runs_per_member: tuple[str, ...], reference: Any,
                 t0: float, common: dict[str, Any]) -> list[dict[str, Recording]]:
    """Per member, its runs by controller name, as recordings on the log's time axis, their metadata naming
    controller, model and member (``common`` holds the keys every run shares)."""
    recs = []
    for i, trace in enumerate(traces):
        member, name = divmod(i, len(runs_per_member))
        meta = {"source": "replay", "controller": runs_per_member[name], "replayed": common["replayed"],
                "params": plants[i].params.as_dict(), "thrust_gains": list(plants[i].thrust_gains),
                "dt_plant": common["dt_plant"], "dt_control": common["dt_control"], "t0_ns": common["t0_ns"],
                "disturbance": common["disturbance"], "member": member - 1 if member else None}
        recs.append(shifted(build_recording(trace, common["dt_control"], meta, reference), t0))
    per = len(runs_per_member)
    return [dict(zip(runs_per_member, recs[i * per:(i + 1) * per])) for i in range(len(recs) // per)]


def _replay_info(window: Any, tau: pd.DataFrame, w_bar: str, bound: ObservedBound, deployed: dict[str, Any],
                 reference: Any, disturbance: Any, current: str, duration_s: float) -> dict[str, Any]:
    """The result's ``info``: reconstruction, CBF bounds, controller settings, water and duration."""
    info = {"window_s": window, "reconstruction": dict(tau.attrs), "w_bar_mode": w_bar,
            "observed_w_bar": bound.w_bar, "observed_w_bar_yaw": bound.w_bar_yaw,
            **_cbf_bound(deployed.values(), bound),
            "controller_settings": {k: d.to_dict() for k, d in deployed.items()},
            "barrier_reference": getattr(reference, "name", "logged"),
            "disturbance": _water_name(disturbance), "current": current,
            "duration_s": duration_s}
    if "uc" in tau.columns:
        info["current_estimate"] = _current_summary(tau)
    return info


def _water(disturbance: Any, taus: list[pd.DataFrame], members: list[Member], rec: Recording, tab: pd.DataFrame,
           per_member: int, current: str) -> tuple[np.ndarray, np.ndarray | None, pd.DataFrame]:
    """The water of every run, ``per_member`` runs per member: inertial forces ``(runs, n, 3)``, currents
    ``(runs, n, 2)`` or None, and the nominal τ̂ as the result reports it (with the current estimate)."""
    t = tab.index.to_numpy(float)
    runs = len(members) * per_member
    if isinstance(disturbance, pd.DataFrame):  # a given table; a current in it (uc, vc) acts as a velocity
        given_t = disturbance.index.to_numpy(float)

        def at(cols: tuple[str, ...]) -> np.ndarray:
            one = np.stack([np.interp(t, given_t, disturbance[c].to_numpy(float)) for c in cols], axis=1)
            return np.stack([one] * runs)

        has_current = {"uc", "vc"} <= set(disturbance.columns)
        return at(("X", "Y", "N")), at(("uc", "vc")) if has_current else None, taus[0]
    tau0, currents = taus[0], None
    if current == "estimated":
        from fieldkit.replay.current import split_current

        splits = [split_current(tau, tab, m.params) for tau, m in zip(taus, members)]
        forces = np.stack([sp[["X", "Y", "N"]].to_numpy(float) for sp in splits for _ in range(per_member)])
        currents = np.stack([sp[["uc", "vc"]].to_numpy(float) for sp in splits for _ in range(per_member)])
        tau0 = _with_current(taus[0], splits[0], rec, tab)
    else:
        forces = np.stack([tau[["X", "Y", "N"]].to_numpy(float) for tau in taus for _ in range(per_member)])
    if disturbance == "zero":  # still water; the result still reports what was reconstructed
        return np.zeros_like(forces), None, tau0
    return forces, currents, tau0


def _cbf_bound(deployed: Any, observed: ObservedBound) -> dict[str, float]:
    """``w_bar``, ``w_bar_yaw``: the robust margin the replayed CBF ran with (the observed one without a CBF)."""
    cbf = next((d.cbf for d in deployed if d.cbf is not None), None)
    if cbf is None:
        return {"w_bar": observed.w_bar, "w_bar_yaw": observed.w_bar_yaw}
    return {"w_bar": float(cbf.w_bar), "w_bar_yaw": float(cbf.w_bar_yaw)}


def _water_name(disturbance: Any) -> str:
    if isinstance(disturbance, TrueWater):
        return f"true process (seed {disturbance.seed})"
    if isinstance(disturbance, pd.DataFrame):
        return "given force table"
    return str(disturbance)


def source_name(rec: Recording) -> str:
    paths = rec.meta.get("paths")
    return str(paths[0]) if paths else str(rec.meta.get("source", "recording"))


def _summarise(rec: Recording, tab: pd.DataFrame, per_member: list[dict[str, Recording]], members: list[Member],
               names: tuple[str, ...], logged_name: str, tau: pd.DataFrame, pfile: ParameterFile,
               ensemble: int | None, seed: int, t_start_s: float, source: str | None,
               info: dict[str, Any]) -> ReplayResult:
    nominal = per_member[0]
    logged_state = tab[list(STATE_COLUMNS)]
    runs = {"logged": rec, "closure": nominal[logged_name], **{name: nominal[name] for name in names}}
    metrics = {name: run_metrics(r, t_start_s) for name, r in runs.items()}
    from fieldkit.replay.trust import closure_errors

    info = dict(info)
    info.update(closure_errors(nominal[logged_name], logged_state, t_start_s))
    closure = info["closure_error_m"]
    differences: dict[str, dict[str, Any]] = {}
    for name in names:
        if name == logged_name:
            continue
        m, c, lg = metrics[name], metrics["closure"], metrics["logged"]
        differences[name] = {"mae_pct": _pct(m["mae_m"], c["mae_m"]), "effort_pct": _pct(m["effort_n"], c["effort_n"]),
                             "mae_pct_vs_logged": _pct(m["mae_m"], lg["mae_m"]),
                             "effort_pct_vs_logged": _pct(m["effort_n"], lg["effort_n"]), "band95": None}
    table = None
    if ensemble is not None:
        rows = []
        for k, (member, runs_m) in enumerate(zip(members[1:], per_member[1:])):
            err = closure_errors(runs_m[logged_name], logged_state, t_start_s)["closure_error_m"]
            for name, r in runs_m.items():
                mm = tracking_metrics(r, t_start_s=t_start_s)
                rows.append({"member": k, "controller": name, "mae_m": mm.mae_m, "effort_n": mm.effort_n,
                             "closure_error_m": err, "failed_solves": failed_solves(r), **member.drawn})
        table = pd.DataFrame(rows)
        # a member whose runs had failed solves is listed in ensemble.parquet but kept out of every band
        failed_members = set(table.loc[table["failed_solves"] > 0, "member"])
        info["ensemble_members_with_failed_solves"] = len(failed_members)
        clean = table[~table["member"].isin(failed_members)]
        closure_b = band(clean.groupby("member")["closure_error_m"].first())
        info["closure_error_median_m"], info["closure_error_band95_m"] = closure_b["median"], closure_b["band95"]
        for name in ("closure", *names):
            run_name = logged_name if name == "closure" else name
            sub = clean[clean["controller"] == run_name]
            metrics[name] = {**metrics[name], "median": {k: band(sub[k])["median"] for k in ("mae_m", "effort_n")},
                             "band95": {k: band(sub[k])["band95"] for k in ("mae_m", "effort_n")}}
        base = clean[clean["controller"] == logged_name].set_index("member")
        for name in differences:
            sub = clean[clean["controller"] == name].set_index("member")
            mae = 100.0 * (sub["mae_m"] - base["mae_m"]) / base["mae_m"]
            eff = 100.0 * (sub["effort_n"] - base["effort_n"]) / base["effort_n"]
            differences[name]["median"] = {"mae_pct": band(mae)["median"], "effort_pct": band(eff)["median"]}
            differences[name]["band95"] = {"mae_pct": band(mae)["band95"], "effort_pct": band(eff)["band95"]}
        info["ensemble_seed"] = seed
    info["solver_failures"] = {name: m["failed_solves"] for name, m in metrics.items() if m["failed_solves"]}
    return ReplayResult(mode="closed-loop", source=source or source_name(rec), logged_controller=logged_name,
                        controllers=names, runs=runs, metrics=metrics, differences=differences,
                        closure_error_m=closure, disturbance=tau, disturbance_rms_error=disturbance_rms_error(tau),
                        ensemble=table, params=pfile.path, t_start_s=t_start_s, info=info)
