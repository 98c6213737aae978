"""Range checks shared by the library entry points: seeds, durations, physical parameter ranges.

Absurd values are refused up front with the allowed range, instead of
failing deep inside a solver or running for a year. Messages name the
quantity, never a CLI flag (the CLI adds its own flag names).
"""

from __future__ import annotations

import math
import operator
from typing import TYPE_CHECKING, Any

from fieldkit.errors import ConfigError

if TYPE_CHECKING:
    from fieldkit.model.params import VesselParams

__all__ = ["MAX_SEED", "MAX_DURATION_S", "MAX_DISTURBANCE_SCALE", "PHYSICAL_RANGES", "check_seed",
           "check_physical", "check_number"]

#: Largest seed accepted (numpy's generators take any non-negative integer; 2**63 - 1 keeps it an int64).
MAX_SEED = 2**63 - 1
#: Longest simulated run [s]: one day.
MAX_DURATION_S = 86_400.0
#: Largest non-dimensional disturbance scale (the paper's river is 1.0).
MAX_DISTURBANCE_SCALE = 100.0
#: Physically plausible range of every vessel parameter, from a model boat to a small ship.
PHYSICAL_RANGES: dict[str, tuple[float, float, str]] = {
    "m11": (0.1, 1e6, "kg"), "m22": (0.1, 1e6, "kg"), "m33": (1e-3, 1e7, "kg m^2"),
    "d11": (1e-3, 1e6, "kg/s"), "d22": (1e-3, 1e6, "kg/s"), "d33": (1e-4, 1e7, "kg m^2/s"),
    "a_d": (1e-3, 100.0, "m"), "b_d": (1e-3, 100.0, "m"), "f_max": (1e-3, 1e6, "N"),
}


def check_number(name: str, value: Any, low: float, high: float, unit: str = "", low_open: bool = False) -> float:
    """``value`` as a float if it is a finite number in ``[low, high]`` (``(low, high]`` with ``low_open``).

    Raises:
        ConfigError: not a number, NaN, infinite or out of range; the message gives the range.
    """
    span = f"{'(' if low_open else '['}{low:g}, {high:g}]{' ' + unit if unit else ''}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{name} must be a number in {span}, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and (v > low if low_open else v >= low) and v <= high):
        raise ConfigError(f"{name} must be in {span}, got {value!r}")
    return v


def check_seed(seed: Any) -> int:
    """``seed`` if it is an integer in ``[0, 2**63 - 1]``.

    Raises:
        ConfigError: a negative, fractional or too large seed.
    """
    try:
        value = None if isinstance(seed, bool) else operator.index(seed)  # int and numpy integers
    except TypeError:
        value = None
    if value is None or not 0 <= value <= MAX_SEED:
        raise ConfigError(f"a seed must be an integer in [0, {MAX_SEED}] (2**63 - 1), got {seed!r}")
    return value


def check_physical(params: VesselParams, source: str = "vessel parameters") -> VesselParams:
    """``params`` if every value lies in :data:`PHYSICAL_RANGES`.

    :class:`~fieldkit.model.params.VesselParams` itself only requires
    positive values (an optimiser may visit odd ones); a parameter file a user
    hands in must also describe a boat: a mass of 1e-300 kg makes every
    solver fail or divide by zero far from where the value came from.

    Raises:
        ConfigError: names the first parameter out of range, its unit and range.
    """
    for name, (low, high, unit) in PHYSICAL_RANGES.items():
        value = getattr(params, name)
        if not low <= value <= high:
            raise ConfigError(f"{source}: {name} = {value:g} {unit} is outside the physical range "
                              f"[{low:g}, {high:g}] {unit}")
    return params
