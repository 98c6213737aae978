"""Vessel model: parameters, dynamics (casadi, one definition) and frames."""

from fieldkit.model.dynamics import VesselModel, casadi_ode, casadi_rk4, thrust_matrix
from fieldkit.model.frames import enu_to_internal, internal_to_enu, wrap_angle
from fieldkit.model.params import HYDRO_NAMES, PARAM_NAMES, VesselParams

__all__ = ["VesselParams", "PARAM_NAMES", "HYDRO_NAMES", "VesselModel", "casadi_ode", "casadi_rk4",
           "thrust_matrix", "wrap_angle", "enu_to_internal", "internal_to_enu"]
