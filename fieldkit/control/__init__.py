"""Controllers behind one interface: ``step(t, x, ref) -> (f, info)``.

The NMPC and the CBF filter pull in casadi and osqp, so they are imported on
first access (``fieldkit.control.NMPCController``), not with this package.
"""

from fieldkit.control.base import Controller, HeldController, allocate
from fieldkit.control.baseline import BaselineController, BaselineSettings
from fieldkit.control.registry import CONTROLLER_NAMES, make_controller
from fieldkit.lazy import lazy_exports

__all__ = ["Controller", "HeldController", "allocate", "BaselineController", "BaselineSettings",
           "CONTROLLER_NAMES", "make_controller", "NMPCController", "NMPCSettings", "CBFFilter", "CBFSettings"]

_LAZY = {"NMPCController": "fieldkit.control.nmpc", "NMPCSettings": "fieldkit.control.nmpc_settings",
         "CBFFilter": "fieldkit.control.cbf", "CBFSettings": "fieldkit.control.cbf_settings"}

__getattr__, __dir__ = lazy_exports(__name__, _LAZY, globals())
