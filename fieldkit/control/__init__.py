"""Controllers behind one interface: ``step(t, x, ref) -> (f, info)``.

The NMPC and the CBF filter pull in casadi and osqp, so they are imported on
first access (``fieldkit.control.NMPCController``), not with this package.
"""

from typing import Any

from fieldkit.control.base import Controller, HeldController, allocate
from fieldkit.control.baseline import BaselineController, BaselineSettings
from fieldkit.control.registry import CONTROLLER_NAMES, make_controller

__all__ = ["Controller", "HeldController", "allocate", "BaselineController", "BaselineSettings",
           "CONTROLLER_NAMES", "make_controller", "NMPCController", "NMPCSettings", "CBFFilter", "CBFSettings"]

_LAZY = {"NMPCController": "fieldkit.control.nmpc", "NMPCSettings": "fieldkit.control.nmpc_settings",
         "CBFFilter": "fieldkit.control.cbf", "CBFSettings": "fieldkit.control.cbf"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'fieldkit.control' has no attribute {name!r}")
