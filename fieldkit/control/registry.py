"""Controllers by name, for the CLI and the replay.

=====================  ==========================================================
``baseline``           computed-torque PD with feed-forward
``mpc``                the paper's NMPC (weights Wq, WN, Wu of eqs. 15–19)
``mpc-stiff``          the NMPC with position weights 100 (a strong, honest baseline)
``mpc-cbf``            ``mpc`` inside the robust HOCBF tube filter, unweighted QP norm (the paper)
``mpc-cbf-weighted``   the same filter with the acceleration-weighted norm, W ≈ diag(4, 4, 1, 1)
``excitation``         open-loop identification excitation (options ``duration_s``, ``seed``)
=====================  ==========================================================

``excitation`` is not a tracking controller, so it is listed in :data:`OPEN_LOOP_NAMES`,
not in :data:`CONTROLLER_NAMES` (the controllers a comparison runs).
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fieldkit.control.base import Controller
from fieldkit.errors import ConfigError
from fieldkit.model.params import VesselParams

if TYPE_CHECKING:
    from fieldkit.control.cbf import CBFSettings
    from fieldkit.control.nmpc_settings import NMPCSettings

__all__ = ["CONTROLLER_NAMES", "OPEN_LOOP_NAMES", "make_controller", "controller_settings_of", "REPORTED_NMPC",
           "REPORTED_CBF"]

#: The settings a controller's info reports (and a replay can take back): NMPC and CBF fields.
REPORTED_NMPC: tuple[str, ...] = ("horizon", "dt", "q", "q_terminal", "r", "u_ref", "f_max", "solver")
REPORTED_CBF: tuple[str, ...] = ("c", "k", "w_bar", "w_bar_yaw", "norm", "weights", "barrier")

CONTROLLER_NAMES: tuple[str, ...] = ("baseline", "mpc", "mpc-stiff", "mpc-cbf", "mpc-cbf-weighted")
#: Registered controllers that ignore the state: thrust programs played open loop.
OPEN_LOOP_NAMES: tuple[str, ...] = ("excitation",)
_OPTIONS = {"cbf_norm": ("mpc-cbf", "mpc-cbf-weighted"), "duration_s": ("excitation",), "seed": ("excitation",)}


def make_controller(name: str, params: VesselParams | None = None, *, solver: str | None = None,
                    config: str | Path | None = None, nmpc_settings: NMPCSettings | None = None,
                    cbf_settings: CBFSettings | None = None, disturbance_bound: Any = None,
                    cache_dir: Path | None = None, **options: Any) -> Controller:
    """Build the controller called ``name`` (see :data:`CONTROLLER_NAMES`).

    Args:
        params: Vessel parameters of the controller's model.
        solver: NMPC solver, ``"rti"`` or ``"converged"`` (default: the settings').
        config: TOML file with ``[nmpc]`` and/or ``[cbf]`` tables applied on top of the preset.
        nmpc_settings, cbf_settings: Settings objects (instead of the presets).
        disturbance_bound: A :class:`fieldkit.sim.bounds.DisturbanceBound` (or anything with
            ``w_bar`` and ``w_bar_yaw``): the robust margin of the scenario being run. Without
            it the CBF keeps its settings' w̄ (the paper scenario at scale 1).
        cache_dir: Cache of compiled solvers.
        options: ``cbf_norm="unweighted"|"acceleration"`` for the CBF controllers;
            ``duration_s`` (required) and ``seed`` for ``excitation``.
    """
    params = params or VesselParams()
    unknown = set(options) - set(_OPTIONS)
    if unknown:
        raise ConfigError(f"unknown controller option(s): {', '.join(sorted(unknown))}")
    if name in OPEN_LOOP_NAMES:
        return _open_loop(name, params, options)
    if name == "baseline":
        from fieldkit.control.baseline import BaselineController

        return BaselineController(params)
    if name not in CONTROLLER_NAMES:
        raise ConfigError(f"unknown controller {name!r}; choose one of: "
                          f"{', '.join(CONTROLLER_NAMES + OPEN_LOOP_NAMES)}")
    from fieldkit.control.cbf import CBFFilter, CBFSettings
    from fieldkit.control.nmpc import NMPCController
    from fieldkit.control.nmpc_settings import NMPCSettings, nmpc_preset

    preset = "mpc-stiff" if name == "mpc-stiff" else "mpc"
    nmpc = nmpc_settings or nmpc_preset(preset)
    if config is not None:
        nmpc = NMPCSettings.load(config, base=nmpc)
    if solver is not None:
        nmpc = nmpc.replace(solver=solver)
    inner = NMPCController(params, nmpc, name=preset, cache_dir=cache_dir)
    if name in ("mpc", "mpc-stiff"):
        return inner
    cbf = cbf_settings or CBFSettings(norm="acceleration" if name == "mpc-cbf-weighted" else "unweighted")
    if disturbance_bound is not None:  # the scenario's w̄; an explicit [cbf] w_bar in ``config`` still wins
        cbf = cbf.replace(w_bar=float(disturbance_bound.w_bar), w_bar_yaw=float(disturbance_bound.w_bar_yaw))
    if config is not None:
        cbf = CBFSettings.load(config, base=cbf)
    if "cbf_norm" in options:
        cbf = cbf.replace(norm=options["cbf_norm"])
    return CBFFilter(inner, params, cbf, name=name, cache_dir=cache_dir)


def _open_loop(name: str, params: VesselParams, options: dict[str, Any]) -> Controller:
    """The thrust program ``name`` (only ``excitation`` today) over ``duration_s`` seconds."""
    from fieldkit.control.excitation import ExcitationController

    wrong = sorted(k for k in options if name not in _OPTIONS[k])
    if wrong:
        raise ConfigError(f"controller option(s) {', '.join(wrong)} do not apply to {name!r}")
    duration = options.get("duration_s")
    if duration is None or not float(duration) > 0:
        raise ConfigError(f"the {name!r} controller needs a positive duration_s, got {duration!r}")
    return ExcitationController(float(duration), seed=int(options.get("seed", 0)), params=params)


def controller_settings_of(controller: Any) -> dict[str, dict[str, Any]]:
    """The settings a controller object runs with, as its controller info logs them (``nmpc``/``cbf`` tables)."""
    out: dict[str, dict[str, Any]] = {}
    cbf = getattr(controller, "settings", None) if hasattr(controller, "inner") else None
    inner = getattr(controller, "inner", controller)
    nmpc = getattr(inner, "settings", None)
    if nmpc is not None and hasattr(nmpc, "q"):
        out["nmpc"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(nmpc).items() if k in REPORTED_NMPC and v is not None}
    if cbf is not None and hasattr(cbf, "w_bar"):
        out["cbf"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cbf).items() if k in REPORTED_CBF and v is not None}
    return out
