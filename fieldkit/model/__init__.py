"""Vessel model: parameters, dynamics (casadi, one definition) and frames.

The names are imported on first access, so a module that needs only the frames
(``fieldkit.model.frames``) does not build the model's classes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from fieldkit.lazy import lazy_exports

if TYPE_CHECKING:
    from fieldkit.model.dynamics import VesselModel, casadi_ode, casadi_rk4, thrust_matrix
    from fieldkit.model.frames import enu_to_internal, internal_to_enu, wrap_angle
    from fieldkit.model.params import HYDRO_NAMES, PARAM_NAMES, VesselParams

__all__ = ["VesselParams", "PARAM_NAMES", "HYDRO_NAMES", "VesselModel", "casadi_ode", "casadi_rk4",
           "thrust_matrix", "wrap_angle", "enu_to_internal", "internal_to_enu"]

_WHERE = {**dict.fromkeys(("VesselModel", "casadi_ode", "casadi_rk4", "thrust_matrix"), "fieldkit.model.dynamics"),
          **dict.fromkeys(("wrap_angle", "enu_to_internal", "internal_to_enu"), "fieldkit.model.frames"),
          **dict.fromkeys(("VesselParams", "PARAM_NAMES", "HYDRO_NAMES"), "fieldkit.model.params")}

__getattr__, __dir__ = lazy_exports(__name__, _WHERE, globals())
