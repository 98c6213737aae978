"""Open-loop replay: what each controller would have commanded at every logged state.

The controller is stepped at the logged states with the logged reference
(its warm start following the log, as onboard), and its commands compared
with the logged ones: per-thruster RMS difference and the effort of both.
Run with the controller that flew, this checks an onboard implementation
against fieldkit's; with another, it shows how differently it would have
pushed in the same situations (without the feedback a closed-loop replay has).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pandas as pd

from fieldkit.control.registry import check_controller_names
from fieldkit.metrics import control_effort
from fieldkit.model.paramfile import ParameterFile
from fieldkit.model.params import VesselParams
from fieldkit.recording.recording import STATE_COLUMNS, THRUST_COLUMNS, Recording
from fieldkit.replay.deployed import build_controller, deployed_controllers, observed_bound
from fieldkit.replay.logged import failed_solves, logged_reference, reference_for
from fieldkit.replay.pipeline import source_name
from fieldkit.replay.reconstruct import logged_table, reconstruct_disturbance
from fieldkit.replay.result import ReplayResult

__all__ = ["replay_open_loop"]


def replay_open_loop(rec: Recording, controllers: Sequence[str] = ("mpc",), *,
                     parameters: ParameterFile | None = None, logged_controller: str | None = None,
                     solver: str | None = None, config: Any = None, t_start_s: float = 0.0,
                     source: str | None = None, progress: Callable[[float], None] | None = None,
                     w_bar: str = "deployed") -> ReplayResult:
    """Step each controller at the logged states and compare its commands with the logged ones.

    Returns a :class:`ReplayResult` whose ``runs`` hold the logged state with
    each controller's commands as thrust, and whose metrics per controller are
    ``rms_diff_n`` (f1..f4), ``effort_n`` and ``logged_effort_n`` over ``t >= t_start_s``.

    Raises:
        RecordingError: No thrust or no reference.
        ConfigError: An unknown controller.
    """
    names = check_controller_names(controllers)
    pfile = parameters or ParameterFile(VesselParams())
    tab = logged_table(rec)
    t0 = float(tab.index[0])
    tau = reconstruct_disturbance(rec, pfile.params, pfile.thrust_gains, table=tab)
    bound = observed_bound(tau, pfile.params)
    deployed = deployed_controllers(names, rec, config, solver, w_bar, bound)
    reference = reference_for(logged_reference(rec, t0), deployed.values())
    t = tab.index.to_numpy(float)
    states = tab[list(STATE_COLUMNS)].to_numpy(float)
    logged_f = tab[list(THRUST_COLUMNS)].to_numpy(float)
    window = t >= t_start_s
    index = pd.Index(t, name="t_s")
    ref_table = pd.DataFrame(reference.state(t - t0), index=index, columns=list(STATE_COLUMNS))
    runs: dict[str, Recording] = {"logged": rec}
    metrics: dict[str, dict[str, Any]] = {}
    total = len(names) * len(t)
    for i, name in enumerate(names):
        ctrl = build_controller(deployed[name], pfile.params)
        ctrl.reset()
        f_max = pfile.params.f_max
        out = np.zeros_like(logged_f)
        rows = []
        for k in range(len(t)):
            f, info = ctrl.step(float(t[k] - t0), states[k].copy(), reference)
            out[k] = np.clip(np.asarray(f, float), -f_max, f_max)
            row = {"solve_ms": info.get("solve_ms", np.nan), "status": str(info.get("status", "ok"))}
            if "relaxed" in info:
                row["relaxed"] = bool(info["relaxed"])
            rows.append(row)
            if progress is not None and k % 50 == 0:
                progress((i * len(t) + k) / total)
        tables = {"state": tab[list(STATE_COLUMNS)],
                  "thrust": pd.DataFrame(out, index=index, columns=list(THRUST_COLUMNS)),
                  "reference": ref_table, "controller": pd.DataFrame(rows, index=index)}
        runs[name] = Recording(tables, {"source": "replay", "mode": "open-loop", "controller": name,
                                        "replayed": source or source_name(rec), "params": pfile.params.as_dict(),
                                        "t0_ns": int(rec.meta.get("t0_ns", 0) or 0)})
        diff = out[window] - logged_f[window]
        metrics[name] = {"rms_diff_n": np.sqrt(np.mean(diff**2, axis=0)).tolist(),
                         "effort_n": control_effort(out[window]), "logged_effort_n": control_effort(logged_f[window]),
                         "samples": int(window.sum())}
        metrics[name]["failed_solves"] = failed_solves(runs[name])
        metrics[name]["solver_failed"] = metrics[name]["failed_solves"] > 0
    if progress is not None:
        progress(1.0)
    logged_name = logged_controller or rec.meta.get("controller")
    return ReplayResult(mode="open-loop", source=source or source_name(rec),
                        logged_controller=str(logged_name) if logged_name else None, controllers=names, runs=runs,
                        metrics=metrics, params=pfile.path, t_start_s=t_start_s,
                        info={"w_bar": bound.w_bar, "w_bar_yaw": bound.w_bar_yaw, "w_bar_mode": w_bar, "observed_w_bar": bound.w_bar, "observed_w_bar_yaw": bound.w_bar_yaw,
                              "controller_settings": {k: d.to_dict() for k, d in deployed.items()}})
