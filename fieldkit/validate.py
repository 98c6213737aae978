"""Range checks shared by the library entry points: numbers, seeds, durations.

The physical range of a vessel parameter is the parameters' own
(:func:`fieldkit.model.params.check_physical`).

Absurd values are refused up front with the allowed range, instead of
failing deep inside a solver or running for a year. Messages name the
quantity, never a CLI flag (the CLI adds its own flag names).
"""

from __future__ import annotations

import math
import operator
from typing import Any

from fieldkit.errors import ConfigError

__all__ = ["MAX_SEED", "MAX_DURATION_S", "MIN_DURATION_S", "MAX_DISTURBANCE_SCALE", "check_seed", "check_number",
           "check_duration"]

#: Largest seed accepted (numpy's generators take any non-negative integer; 2**63 - 1 keeps it an int64).
MAX_SEED = 2**63 - 1
#: Longest simulated run [s]: one day.
MAX_DURATION_S = 86_400.0
#: Shortest simulated run [s]: one period of the paper's 10 Hz controller.
MIN_DURATION_S = 0.1
#: Largest non-dimensional disturbance scale (the paper's river is 1.0).
MAX_DISTURBANCE_SCALE = 100.0


def _shown(v: float) -> str:
    """A bound or value in a message: integers in full (a seed's 2**63 - 1), floats in ``%g``."""
    return str(v) if isinstance(v, int) else f"{v:g}"


def check_number(name: str, value: Any, low: float, high: float, unit: str = "", low_open: bool = False) -> float:
    """``value`` as a float if it is a finite number in ``[low, high]`` (``(low, high]`` with ``low_open``).

    The one range check of the library and of the CLI's options (``name`` is then the flag).

    Raises:
        ConfigError: not a number, NaN, infinite or out of range; the message gives the range.
    """
    span = f"{'(' if low_open else '['}{_shown(low)}, {_shown(high)}]{' ' + unit if unit else ''}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{name} must be a number in {span}, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and (v > low if low_open else v >= low) and v <= high):
        raise ConfigError(f"{name} must be in {span}, got {_shown(value)}")
    return v


def check_duration(name: str, value: Any, shortest: float = MIN_DURATION_S) -> float:
    """A run length in ``[shortest, MAX_DURATION_S]`` seconds: at least one control period, at most a day.

    The one duration check of the simulator and of the commands' ``--duration``.
    """
    return check_number(name, value, shortest, MAX_DURATION_S, "s (one control period to a day)")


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
