"""Controllers behind one interface: ``step(t, x, ref) -> (f, info)``."""

from fieldkit.control.base import Controller, HeldController, allocate
from fieldkit.control.baseline import BaselineController, BaselineSettings

__all__ = ["Controller", "HeldController", "allocate", "BaselineController", "BaselineSettings"]
