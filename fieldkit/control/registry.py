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

The registry is the one place that builds a controller from its settings:
:func:`check_controller_names` checks the names a command asks for,
:func:`read_controller_config` reads a settings file once (its ``[nmpc]`` and
``[cbf]`` tables), and :func:`make_controller` resolves the NMPC's thrust
bound once and gives it to the NMPC and to the CBF filter around it;
:func:`batch_controllers` steps the controllers of a lockstep batch together.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fieldkit.control.base import Controller
from fieldkit.control.names import CBF_NAMES, CONTROLLER_NAMES, OPEN_LOOP_NAMES
from fieldkit.errors import ConfigError
from fieldkit.model.params import VesselParams

if TYPE_CHECKING:
    from fieldkit.control.cbf import CBFSettings
    from fieldkit.control.nmpc_settings import NMPCSettings

__all__ = ["CONTROLLER_NAMES", "OPEN_LOOP_NAMES", "make_controller", "controller_settings_of", "REPORTED_NMPC",
           "REPORTED_CBF", "check_controller_names", "read_controller_config", "SETTINGS_TABLES",
           "batch_controllers"]

#: The settings a controller's info reports (and a replay can take back): NMPC and CBF fields.
REPORTED_NMPC: tuple[str, ...] = ("horizon", "dt", "q", "q_terminal", "r", "u_ref", "f_max", "solver")
REPORTED_CBF: tuple[str, ...] = ("c", "k", "w_bar", "w_bar_yaw", "norm", "weights", "barrier")

#: The tables of a controller settings file.
SETTINGS_TABLES: tuple[str, ...] = ("nmpc", "cbf")
_OPTIONS = {"cbf_norm": CBF_NAMES, "duration_s": ("excitation",), "seed": ("excitation",)}


def check_controller_names(names: str | Sequence[str]) -> tuple[str, ...]:
    """Registered controller names from ``"mpc,mpc-cbf"`` or a list (order kept, duplicates dropped).

    Raises:
        ConfigError: No name, or a name that is not in :data:`CONTROLLER_NAMES` (before any work).
    """
    given = [n.strip() for n in (names.split(",") if isinstance(names, str) else names) if n.strip()]
    if not given:
        raise ConfigError("no controller given; choose from: " + ", ".join(CONTROLLER_NAMES))
    unknown = [n for n in given if n not in CONTROLLER_NAMES]
    if unknown:
        raise ConfigError(f"unknown controller {unknown[0]!r}; choose from: {', '.join(CONTROLLER_NAMES)}")
    return tuple(dict.fromkeys(given))


def read_controller_config(path: str | Path) -> dict[str, dict[str, Any]]:
    """The ``[nmpc]`` and ``[cbf]`` tables of a controller settings file, read once.

    Raises:
        ConfigError: An unreadable file, a table other than those two, or one that is not a table.
    """
    from fieldkit.config import read_toml

    tables = read_toml(path, "controller settings file")
    unknown = sorted(set(tables) - set(SETTINGS_TABLES))
    if unknown:
        raise ConfigError(f"controller settings file {path}: unknown table(s) {', '.join(unknown)}; "
                          "allowed: [nmpc], [cbf]")
    for key, table in tables.items():
        if not isinstance(table, dict):
            raise ConfigError(f"settings file {path}: [{key}] must be a table")
    return {k: dict(v) for k, v in tables.items()}


def make_controller(name: str, params: VesselParams | None = None, *, solver: str | None = None,
                    config: str | Path | Mapping[str, Any] | None = None, nmpc_settings: NMPCSettings | None = None,
                    cbf_settings: CBFSettings | None = None, disturbance_bound: Any = None,
                    cache_dir: Path | None = None, **options: Any) -> Controller:
    """Build the controller called ``name`` (see :data:`CONTROLLER_NAMES`).

    Args:
        params: Vessel parameters of the controller's model.
        solver: NMPC solver, ``"rti"`` or ``"converged"`` (default: the settings').
        config: TOML file with ``[nmpc]`` and/or ``[cbf]`` tables applied on top of the preset
            (or those tables as :func:`read_controller_config` returns them).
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
    tables, source = _config_tables(config)
    if tables is not None and (name not in CONTROLLER_NAMES or name == "baseline"):
        raise ConfigError(f"controller settings apply to the NMPC controllers, not to {name!r}")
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
    if tables is not None:
        nmpc = NMPCSettings.from_mapping(tables.get("nmpc", {}), base=nmpc, source=source)
    if solver is not None:
        nmpc = nmpc.replace(solver=solver)
    f_max = nmpc.thrust_bound(params.f_max)  # the one thrust bound of the NMPC and of the filter around it
    inner = NMPCController(params, nmpc, name=preset, cache_dir=cache_dir, f_max=f_max)
    if name in ("mpc", "mpc-stiff"):
        return inner
    cbf = cbf_settings or CBFSettings(norm="acceleration" if name == "mpc-cbf-weighted" else "unweighted")
    if disturbance_bound is not None:  # the scenario's w̄; an explicit [cbf] w_bar in ``config`` still wins
        cbf = cbf.replace(w_bar=float(disturbance_bound.w_bar), w_bar_yaw=float(disturbance_bound.w_bar_yaw))
    if tables is not None:
        cbf = CBFSettings.from_mapping(tables.get("cbf", {}), base=cbf, source=source)
    if "cbf_norm" in options:
        cbf = cbf.replace(norm=options["cbf_norm"])
    return CBFFilter(inner, params, cbf, name=name, cache_dir=cache_dir, f_max=f_max)


def batch_controllers(controllers: Sequence[Controller]) -> Any:
    """The controllers of a lockstep batch (one per run, each from :func:`make_controller`) stepped together.

    Returns a :class:`~fieldkit.control.batch.ControllerBatch`: the runs with one controller kind and
    the same structural settings share one compiled call per step (per-run parameters, weights and w̄
    as rows of a constant matrix); every run keeps its own controller as the reference and fallback.
    """
    from fieldkit.control.batch import ControllerBatch

    return ControllerBatch(controllers)


def _config_tables(config: str | Path | Mapping[str, Any] | None) -> tuple[dict[str, dict[str, Any]] | None, str]:
    """The settings tables of ``config`` (a file read once, or tables already read) and its name in messages."""
    if config is None:
        return None, "settings"
    if isinstance(config, Mapping):
        return {k: dict(v) for k, v in config.items()}, "controller settings"
    return read_controller_config(config), str(config)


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
