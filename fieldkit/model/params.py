"""Vessel parameters: the paper's identified values, geometry and limits."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from fieldkit.config import SettingsCheck, read_toml, write_text
from fieldkit.errors import ConfigError

__all__ = ["VesselParams", "PARAM_NAMES", "HYDRO_NAMES", "PHYSICAL_RANGES", "check_physical"]

#: Order of :meth:`VesselParams.to_vector`.
PARAM_NAMES: tuple[str, ...] = ("m11", "m22", "m33", "d11", "d22", "d33", "a_d", "b_d", "f_max")
#: The six hydrodynamic parameters the paper identifies.
HYDRO_NAMES: tuple[str, ...] = PARAM_NAMES[:6]


#: Physically plausible range of every vessel parameter, from a model boat to a small ship.
PHYSICAL_RANGES: dict[str, tuple[float, float, str]] = {
    "m11": (0.1, 1e6, "kg"), "m22": (0.1, 1e6, "kg"), "m33": (1e-3, 1e7, "kg m^2"),
    "d11": (1e-3, 1e6, "kg/s"), "d22": (1e-3, 1e6, "kg/s"), "d33": (1e-4, 1e7, "kg m^2/s"),
    "a_d": (1e-3, 100.0, "m"), "b_d": (1e-3, 100.0, "m"), "f_max": (1e-3, 1e6, "N"),
}


@dataclass(frozen=True)
class VesselParams:
    """3-DOF vessel parameters (DESIGN §3), SI units.

    Attributes:
        m11: Surge mass incl. added mass [kg].
        m22: Sway mass incl. added mass [kg].
        m33: Yaw inertia incl. added inertia [kg m^2].
        d11: Linear surge damping [kg/s].
        d22: Linear sway damping [kg/s].
        d33: Linear yaw damping [kg m^2/s].
        a_d: Lateral distance between the left and right thrusters [m].
        b_d: Longitudinal distance between the anterior and rear thrusters [m].
        f_max: Thrust bound of every thruster, |f_i| <= f_max [N].
    """

    m11: float = 12.0
    m22: float = 24.0
    m33: float = 1.5
    d11: float = 6.0
    d22: float = 8.0
    d33: float = 1.35
    a_d: float = 0.45
    b_d: float = 0.90
    f_max: float = 6.0

    def __post_init__(self) -> None:
        SettingsCheck(self, "vessel parameter").positive(*(f.name for f in fields(self)),
                                                         must="be positive (a finite number > 0)",
                                                         high=math.inf)  # files are held to PHYSICAL_RANGES

    def to_vector(self) -> np.ndarray:
        """Parameters as a float vector in :data:`PARAM_NAMES` order."""
        return np.array([getattr(self, n) for n in PARAM_NAMES], dtype=float)

    @classmethod
    def from_vector(cls, vector: np.ndarray, names: tuple[str, ...] = PARAM_NAMES,
                    base: VesselParams | None = None) -> VesselParams:
        """Build parameters from ``vector`` whose entries are named by ``names``.

        Entries not named are taken from ``base`` (default: the paper's values).
        """
        vector = np.asarray(vector, dtype=float).ravel()
        if vector.size != len(names):
            raise ConfigError(f"expected {len(names)} parameter values ({', '.join(names)}), got {vector.size}")
        unknown = set(names) - set(PARAM_NAMES)
        if unknown:
            raise ConfigError(f"unknown vessel parameter(s): {', '.join(sorted(unknown))}")
        return replace(base or cls(), **{n: float(v) for n, v in zip(names, vector)})

    def as_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def load(cls, path: str | Path) -> VesselParams:
        """Load the ``[vessel]`` table of a TOML file; missing keys keep the paper's values."""
        data = read_toml(path, "parameter file")
        table = data.get("vessel")
        if not isinstance(table, dict):
            raise ConfigError(f"parameter file {path} has no [vessel] table")
        unknown = set(table) - set(PARAM_NAMES)
        if unknown:
            raise ConfigError(
                f"parameter file {path}: unknown key(s) {', '.join(sorted(unknown))} in [vessel]; "
                f"allowed: {', '.join(PARAM_NAMES)}")
        return check_physical(cls(**table), f"parameter file {path}")

    def to_toml(self, comment: str | None = None) -> str:
        lines = [f"# {line}" for line in (comment or "").splitlines()]
        lines.append("[vessel]")
        lines += [f"{n} = {getattr(self, n)!r}" for n in PARAM_NAMES]
        return "\n".join(lines) + "\n"

    def save(self, path: str | Path, comment: str | None = None) -> Path:
        return write_text(path, self.to_toml(comment), "parameter file")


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
