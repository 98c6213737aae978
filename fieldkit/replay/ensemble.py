"""Parameter sets drawn from the identification's covariance, and median + 95 % bands.

The identified parameters are uncertain; :func:`draw_parameter_sets` draws
``N`` sets (seeded) from the Gaussian N(θ̂, Σ) of the parameter file's
``[sysid.covariance]``, so a replay can be repeated once per set and every
number reported as a median with a 95 % band. Draws that leave the physical
range (a mass, damping or gain ≤ 0) are drawn again. A zero covariance gives
N copies of the point estimate, so the band collapses onto it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from fieldkit.errors import ConfigError
from fieldkit.model.paramfile import ParameterFile
from fieldkit.model.params import PARAM_NAMES, VesselParams

__all__ = ["Member", "draw_parameter_sets", "band", "BAND_PERCENTILES"]

#: Percentiles of the 95 % band.
BAND_PERCENTILES = (2.5, 97.5)
_GAIN_NAMES = ("g2", "g3", "g4")


@dataclass(frozen=True)
class Member:
    """One drawn parameter set: the vessel parameters, thrust gains and the drawn values by name."""

    params: VesselParams
    thrust_gains: tuple[float, float, float, float]
    drawn: dict[str, float]


def draw_parameter_sets(pfile: ParameterFile, n: int, seed: int = 0) -> list[Member]:
    """``n`` parameter sets drawn from ``pfile``'s covariance (seeded: the same ``seed`` gives the same sets).

    Raises:
        ConfigError: ``n < 1``, or the parameter file has no covariance.
    """
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ConfigError(f"an ensemble needs at least 1 member, got {n}")
    if pfile.cov is None or not pfile.cov_names:
        where = f" {pfile.path}" if pfile.path else ""
        raise ConfigError(f"the parameter file{where} has no covariance ([sysid.covariance]); write one with "
                          "fieldkit identify (or replay without an ensemble)")
    names = pfile.cov_names
    base = pfile.params
    gains = list(pfile.thrust_gains)
    mean = np.array([_value(base, gains, name) for name in names])
    cov = np.asarray(pfile.cov, float)
    # a PSD square root that tolerates a singular (or zero) covariance
    lam, vec = np.linalg.eigh(cov)
    root = vec * np.sqrt(np.clip(lam, 0.0, None))
    rng = np.random.default_rng(seed)
    members: list[Member] = []
    attempts = 0
    while len(members) < n:
        attempts += 1
        if attempts > 100 * n:
            raise ConfigError("the covariance is so wide that most drawn parameter sets are not physical "
                              "(a mass, damping or gain <= 0); identify the boat from a richer run")
        values = mean + root @ rng.standard_normal(len(names))
        if np.any(values <= 0):
            continue
        drawn = {name: float(v) for name, v in zip(names, values)}
        vessel = {k: v for k, v in drawn.items() if k in PARAM_NAMES}
        g = list(gains)
        for k, name in enumerate(_GAIN_NAMES, start=1):
            if name in drawn:
                g[k] = drawn[name]
        members.append(Member(replace(base, **vessel), (g[0], g[1], g[2], g[3]), drawn))
    return members


def _value(params: VesselParams, gains: Sequence[float], name: str) -> float:
    if name in _GAIN_NAMES:
        return float(gains[_GAIN_NAMES.index(name) + 1])
    return float(getattr(params, name))


def band(values: Any) -> dict[str, Any]:
    """``{"median", "band95": [lo, hi]}`` of ``values`` (NaN entries ignored)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if not v.size:
        return {"median": float("nan"), "band95": [float("nan"), float("nan")]}
    lo, hi = np.percentile(v, BAND_PERCENTILES)
    return {"median": float(np.median(v)), "band95": [float(lo), float(hi)]}
