"""Controllers by name, for the CLI and the replay.

=====================  ==========================================================
``baseline``           computed-torque PD with feed-forward
``mpc``                the paper's NMPC (weights Wq, WN, Wu of eqs. 15–19)
``mpc-stiff``          the NMPC with position weights 100 (a strong, honest baseline)
``mpc-cbf``            ``mpc`` inside the robust HOCBF tube filter, unweighted QP norm (the paper)
``mpc-cbf-weighted``   the same filter with the acceleration-weighted norm, W ≈ diag(4, 4, 1, 1)
=====================  ==========================================================
"""

from __future__ import annotations

from pathlib import Path

from fieldkit.control.base import Controller
from fieldkit.errors import ConfigError
from fieldkit.model.params import VesselParams

__all__ = ["CONTROLLER_NAMES", "make_controller"]

CONTROLLER_NAMES: tuple[str, ...] = ("baseline", "mpc", "mpc-stiff", "mpc-cbf", "mpc-cbf-weighted")


def make_controller(name: str, params: VesselParams | None = None, *, solver: str | None = None,
                    config: str | Path | None = None, nmpc_settings=None, cbf_settings=None,
                    disturbance_bound=None, cache_dir=None, **options) -> Controller:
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
        options: ``cbf_norm="unweighted"|"acceleration"`` for the CBF controllers.
    """
    params = params or VesselParams()
    unknown = set(options) - {"cbf_norm"}
    if unknown:
        raise ConfigError(f"unknown controller option(s): {', '.join(sorted(unknown))}")
    if name == "baseline":
        from fieldkit.control.baseline import BaselineController

        return BaselineController(params)
    if name not in CONTROLLER_NAMES:
        raise ConfigError(f"unknown controller {name!r}; choose one of: {', '.join(CONTROLLER_NAMES)}")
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
