"""Controllers behind one interface: ``step(t, x, ref) -> (f, info)``.

Every name is imported on first access (``fieldkit.control.NMPCController``): the NMPC and the CBF
filter pull in casadi and osqp, and an import's capability table needs only the controllers' names
(:mod:`fieldkit.control.names`), not the controllers.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from fieldkit.lazy import lazy_exports

if TYPE_CHECKING:
    from fieldkit.control.base import Controller, HeldController, allocate
    from fieldkit.control.baseline import BaselineController, BaselineSettings
    from fieldkit.control.cbf import CBFFilter
    from fieldkit.control.cbf_settings import CBFSettings
    from fieldkit.control.names import CONTROLLER_NAMES
    from fieldkit.control.nmpc import NMPCController
    from fieldkit.control.nmpc_settings import NMPCSettings
    from fieldkit.control.registry import make_controller

__all__ = ["Controller", "HeldController", "allocate", "BaselineController", "BaselineSettings",
           "CONTROLLER_NAMES", "make_controller", "NMPCController", "NMPCSettings", "CBFFilter", "CBFSettings"]

_LAZY = {"Controller": "fieldkit.control.base", "HeldController": "fieldkit.control.base",
         "allocate": "fieldkit.control.base", "BaselineController": "fieldkit.control.baseline",
         "BaselineSettings": "fieldkit.control.baseline", "CONTROLLER_NAMES": "fieldkit.control.names",
         "make_controller": "fieldkit.control.registry",
         "NMPCController": "fieldkit.control.nmpc", "NMPCSettings": "fieldkit.control.nmpc_settings",
         "CBFFilter": "fieldkit.control.cbf", "CBFSettings": "fieldkit.control.cbf_settings"}

__getattr__, __dir__ = lazy_exports(__name__, _LAZY, globals())
