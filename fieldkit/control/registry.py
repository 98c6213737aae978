"""Controllers by name, for the CLI and the replay."""

from __future__ import annotations

from fieldkit.control.base import Controller
from fieldkit.errors import ConfigError
from fieldkit.model.params import VesselParams

__all__ = ["CONTROLLER_NAMES", "make_controller"]

CONTROLLER_NAMES: tuple[str, ...] = ("baseline",)


def make_controller(name: str, params: VesselParams | None = None, **options) -> Controller:
    """Build the controller called ``name`` (see :data:`CONTROLLER_NAMES`)."""
    params = params or VesselParams()
    if name == "baseline":
        from fieldkit.control.baseline import BaselineController

        return BaselineController(params)
    raise ConfigError(f"unknown controller {name!r}; choose one of: {', '.join(CONTROLLER_NAMES)}")
