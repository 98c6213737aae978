"""Closed-loop simulation: plant at 100 Hz, controller at 10 Hz with zero-order hold."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pandas as pd

from fieldkit.control.base import Controller
from fieldkit.errors import ModelError, SimulationError
from fieldkit.io.recording import STATE_COLUMNS, THRUST_COLUMNS, Recording
from fieldkit.model.dynamics import VesselModel
from fieldkit.model.frames import wrap_angle
from fieldkit.model.params import VesselParams
from fieldkit.sim.scenarios import Scenario

__all__ = ["simulate"]


def simulate(controller: Controller, scenario: Scenario, *, duration_s: float | None = None,
             seed: int = 0, params: VesselParams | None = None, reference=None, x0=None,
             dt_plant: float = 0.01, dt_control: float = 0.1, imu_rate_hz: float = 50.0,
             progress: Callable[[float], None] | None = None) -> Recording:
    """Simulate ``controller`` on ``scenario`` and return the run as a :class:`Recording`.

    The controller is sampled every ``dt_control`` seconds and its thrust held
    (saturated to ±f_max) over the plant steps of ``dt_plant``. Tables: state,
    thrust (as applied), reference, disturbance (ground truth, mean over each
    control period), imu and controller info. ``progress`` is called with the
    fraction done.
    """
    duration_s = scenario.duration_s if duration_s is None else float(duration_s)
    if not math.isfinite(duration_s) or duration_s <= 0:
        raise SimulationError(f"duration must be a positive number of seconds, got {duration_s}")
    ratio = dt_control / dt_plant
    if dt_plant <= 0 or abs(ratio - round(ratio)) > 1e-9:
        raise SimulationError("the control period must be a whole multiple of the plant step")
    substeps = int(round(ratio))
    imu_every = max(1, int(round(1.0 / (imu_rate_hz * dt_plant))))
    params = params or VesselParams()
    model = VesselModel(params)
    reference = reference or scenario.reference
    dist = scenario.disturbance(seed)
    n = int(round(duration_s / dt_control))
    x = np.asarray(scenario.x0 if x0 is None else x0, float).copy()
    states, thrusts, dist_rows, infos, imu_rows = (np.zeros((n, 6)), np.zeros((n, 4)), np.zeros((n, 5)),
                                                   [], [])
    controller.reset()
    for k in range(n):
        t = k * dt_control
        states[k] = x
        f, info = controller.step(t, x.copy(), reference)
        f = model.saturate(f)
        if not np.all(np.isfinite(f)):
            raise SimulationError(f"controller {controller.name!r} returned non-finite thrust at t={t:.2f} s")
        thrusts[k] = f
        infos.append((info.get("solve_ms", np.nan), str(info.get("status", "ok")), info.get("relaxed")))
        acc = np.zeros(5)
        for j in range(substeps):
            xl = x.tolist()
            nu_c, tau = dist.step(dt_plant, xl[2], xl[3], xl[4])
            if j % imu_every == 0:
                xdot = model.ode(x, f, nu_c, tau)
                imu_rows.append((t + j * dt_plant, -x[5], xdot[3] - x[5] * x[4], xdot[4] + x[5] * x[3]))
            try:
                x = model.step(xl, f, dt_plant, nu_c, tau)
            except ModelError as err:
                raise SimulationError(f"simulation diverged at t={t + j * dt_plant:.2f} s: {err}") from err
            acc += (*tau, *dist.current_inertial())
        dist_rows[k] = acc / substeps
        x[2] = float(wrap_angle(x[2]))
        if progress is not None and k % 50 == 0:
            progress(k / n)
    if progress is not None:
        progress(1.0)
    t_s = pd.Index(np.arange(n) * dt_control, name="t_s")
    imu = np.asarray(imu_rows)
    tables = {
        "state": pd.DataFrame(states, index=t_s, columns=list(STATE_COLUMNS)),
        "thrust": pd.DataFrame(thrusts, index=t_s, columns=list(THRUST_COLUMNS)),
        "reference": pd.DataFrame(reference.state(t_s.to_numpy()), index=t_s, columns=list(STATE_COLUMNS)),
        "disturbance": pd.DataFrame(dist_rows, index=t_s, columns=["X", "Y", "N", "uc", "vc"]),
        "imu": pd.DataFrame({"wz": -imu[:, 1], "ax": imu[:, 2], "ay": imu[:, 3]},
                            index=pd.Index(imu[:, 0], name="t_s")),
        "controller": pd.DataFrame({"solve_ms": [i[0] for i in infos], "status": [i[1] for i in infos],
                                    **({"relaxed": [bool(i[2]) for i in infos]}
                                       if infos and all(i[2] is not None for i in infos) else {})},
                                   index=t_s),
    }
    meta = {"source": "simulation", "scenario": scenario.name, "scale": scenario.scale, "seed": seed,
            "controller": controller.name, "reference": reference.name, "params": params.as_dict(),
            "dt_plant": dt_plant, "dt_control": dt_control, "t0_ns": 0}
    return Recording(tables, meta)
