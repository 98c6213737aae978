"""Physical constants (floor 0, like :mod:`fieldkit.errors`), defined once for the simulator and the writers."""

from __future__ import annotations

__all__ = ["GRAVITY"]

#: Standard gravity [m/s²] (ISO 80000-3): the wave dispersion relation of the simulator and the
#: +z reading of a resting IMU (REP-145) use the same value.
GRAVITY = 9.80665
