"""The controller a replay runs is the one the lab would deploy (DESIGN §7), and the result says why.

Every setting of a replayed controller comes, in this order, from

1. the user's controller settings file (``--controller-config``: ``[nmpc]``
   and ``[cbf]`` tables, as for ``fieldkit simulate``);
2. the recording's controller info (``controller_settings`` in its metadata:
   the ``settings`` entry of ``/controller/info`` that fieldkit's own
   controllers log, a JSON object with ``nmpc`` and ``cbf`` tables);
3. fieldkit's documented defaults (the paper's NMPC weights; the tube filter
   of :class:`~fieldkit.control.cbf.CBFSettings`: c = 0.2 m, k = (2, 2),
   w̄ = 0.2113 m/s², w̄_r = 0.0904 rad/s², the bound of the paper scenario at
   scale 1, barrier ``auto``).

A CBF's robust margin is fitted to the reconstructed disturbance
(:func:`observed_bound`) only when asked (``w_bar="observed"``): the filter a
lab flew did not know the water it would meet. The barrier ``auto`` takes the
exact path function when the logged reference is a sine (fitted by
:func:`~fieldkit.sim.reference.fit_sine_path`), as the simulator's filter
does on the paper's path, else the cross-track error.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from fieldkit.control.registry import REPORTED_CBF as _REPORTED_CBF
from fieldkit.control.registry import REPORTED_NMPC as _REPORTED_NMPC
from fieldkit.control.registry import SETTINGS_TABLES as _TABLES
from fieldkit.control.registry import controller_settings_of, read_controller_config
from fieldkit.errors import ConfigError
from fieldkit.io.controller_info import parse_controller_settings
from fieldkit.model.params import VesselParams
from fieldkit.recording.recording import Recording

__all__ = ["ObservedBound", "observed_bound", "DeployedController", "deployed_controllers", "W_BAR_MODES",
           "parse_controller_settings", "controller_settings_of", "build_controller"]

#: How a CBF's robust margin is chosen: the deployed setting, or fitted to the reconstructed disturbance.
W_BAR_MODES: tuple[str, ...] = ("deployed", "observed")


@dataclass(frozen=True)
class ObservedBound:
    """The robust margin of a CBF filter taken from the reconstructed disturbance [m/s², rad/s²]."""

    w_bar: float
    w_bar_yaw: float


def observed_bound(tau: pd.DataFrame, params: VesselParams) -> ObservedBound:
    """The largest disturbance acceleration the boat met: max ‖(X, Y)‖ / min(m11, m22) and max |N| / m33."""
    force = np.hypot(tau["X"].to_numpy(float), tau["Y"].to_numpy(float))
    return ObservedBound(float(np.max(force)) / min(params.m11, params.m22),
                         float(np.max(np.abs(tau["N"].to_numpy(float)))) / params.m33)


@dataclass(frozen=True)
class DeployedController:
    """One replayed controller: its settings objects and where each setting came from."""

    name: str
    nmpc: Any
    cbf: Any
    sources: dict[str, str]

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"sources": dict(self.sources)}
        if self.nmpc is not None:
            out["nmpc"] = {k: _plain(v) for k, v in asdict(self.nmpc).items() if k in _REPORTED_NMPC}
        if self.cbf is not None:
            out["cbf"] = {k: _plain(v) for k, v in asdict(self.cbf).items() if k in _REPORTED_CBF}
        return out


def _plain(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


def deployed_controllers(names: tuple[str, ...], rec: Recording, config: str | Path | None,
                         solver: str | None, w_bar: str = "deployed",
                         observed: ObservedBound | None = None) -> dict[str, DeployedController]:
    """The settings of each controller in ``names`` (see the module docstring for the order).

    Raises:
        ConfigError: Unknown ``w_bar`` mode, a bad settings file or bad logged settings.
    """
    from fieldkit.control.cbf import CBFSettings
    from fieldkit.control.nmpc_settings import NMPCSettings, nmpc_preset

    if w_bar not in W_BAR_MODES:
        raise ConfigError(f"unknown w_bar mode {w_bar!r}; choose one of: {', '.join(W_BAR_MODES)}")
    layers: list[tuple[str, dict[str, dict[str, Any]]]] = []
    if config is not None:
        layers.append((f"controller config {config}", read_controller_config(config)))
    logged = rec.meta.get("controller_settings")
    info: dict[str, dict[str, Any]] = {}
    if isinstance(logged, dict) and logged:
        info = {k: dict(v) for k, v in logged.items() if k in _TABLES and isinstance(v, dict)}
    ran = str(rec.meta.get("controller") or "")
    out: dict[str, DeployedController] = {}
    for name in names:
        sources: dict[str, str] = {}
        nmpc = cbf = None
        # the logged settings describe the controller that ran: its NMPC weights carry over to controllers built
        # on the same NMPC preset (an mpc-cbf around the mpc that flew), never to another preset (mpc-stiff)
        own = {k: v for k, v in info.items() if k == "cbf" or _preset(name) == _preset(ran)}
        name_layers = layers + ([("recording's controller info", own)] if own else [])
        if name not in ("baseline",):
            nmpc = nmpc_preset(_preset(name))
            nmpc, sources = _layered(NMPCSettings, nmpc, "nmpc", name_layers, sources)
            if solver is not None:
                nmpc = nmpc.replace(solver=solver)
                sources["nmpc.solver"] = "command line"
        if name in ("mpc-cbf", "mpc-cbf-weighted"):
            cbf = CBFSettings(norm="acceleration" if name == "mpc-cbf-weighted" else "unweighted")
            cbf, sources = _layered(CBFSettings, cbf, "cbf", name_layers, sources)
            if w_bar == "observed":
                if observed is None:
                    raise ConfigError("w_bar='observed' needs the reconstructed disturbance")
                cbf = cbf.replace(w_bar=observed.w_bar, w_bar_yaw=observed.w_bar_yaw)
                sources["cbf.w_bar"] = sources["cbf.w_bar_yaw"] = "observed (fitted to the reconstructed disturbance)"
        out[name] = DeployedController(name, nmpc, cbf, sources)
    return out


def _preset(name: str) -> str:
    return "mpc-stiff" if name == "mpc-stiff" else "mpc"


def _layered(cls: Any, base: Any, table: str, layers: list[tuple[str, dict[str, dict[str, Any]]]],
             sources: dict[str, str]) -> tuple[Any, dict[str, str]]:
    """``base`` with each layer's ``[table]`` applied, the lowest priority first; the source of every field."""
    sources = dict(sources)
    names = [f.name for f in fields(cls)]
    for field_name in names:
        if field_name in _REPORTED_NMPC + _REPORTED_CBF:
            sources.setdefault(f"{table}.{field_name}", "fieldkit default")
    settings = base
    for label, tables in reversed(layers):
        values = tables.get(table)
        if not values:
            continue
        settings = cls.from_mapping(values, base=settings, source=label)
        for key in values:
            sources[f"{table}.{key}"] = label
    return settings, sources


def build_controller(deployed: DeployedController, params: VesselParams) -> Any:
    """The controller ``deployed`` describes, its model ``params`` (the identified boat)."""
    from fieldkit.control.registry import make_controller

    return make_controller(deployed.name, params, nmpc_settings=deployed.nmpc, cbf_settings=deployed.cbf)
