"""Read a parameter file back: the ``[vessel]`` table and what ``[sysid]`` says about it.

``fieldkit identify --out params.toml`` writes the identified parameters
(``[vessel]``), the thrusters' delivered/commanded gains
(``[sysid] thrust_gains``) and the full covariance of the fitted parameters
(``[sysid.covariance] names``, ``matrix``). :func:`load_parameter_file` gives
all three as one frozen :class:`ParameterFile`, so a simulation or replay
uses the gains and an ensemble can draw parameter sets from the covariance.
A file with only ``[vessel]`` (hand-written) loads with unit gains and no
covariance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fieldkit.config import is_number, read_toml
from fieldkit.errors import ConfigError
from fieldkit.model.params import PARAM_NAMES, VesselParams

__all__ = ["ParameterFile", "load_parameter_file", "MAX_RELATIVE_STD"]

#: Largest standard deviation of a parameter in ``[sysid.covariance]``, as a multiple of its value.
MAX_RELATIVE_STD = 10.0


@dataclass(frozen=True)
class ParameterFile:
    """The contents of a parameter file.

    Attributes:
        params: The vessel parameters of ``[vessel]``.
        thrust_gains: Delivered/commanded gain of f1..f4 (all 1 when the file has none).
        cov_names: Names of the parameters the covariance is about (fit order), or ``()``.
        cov: Their covariance matrix (read-only), or ``None`` when the file has none.
        path: Where it was read from.
    """

    params: VesselParams
    thrust_gains: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    cov_names: tuple[str, ...] = ()
    cov: np.ndarray | None = None
    path: str | None = None

    def __post_init__(self) -> None:
        if self.cov is not None:
            cov = np.array(self.cov, dtype=float, copy=True)
            cov.flags.writeable = False
            object.__setattr__(self, "cov", cov)


def load_parameter_file(path: str | Path) -> ParameterFile:
    """Load ``[vessel]`` and, when present, ``[sysid] thrust_gains`` and ``[sysid.covariance]``.

    Raises:
        ConfigError: A missing or invalid file, gains that are not four positive numbers,
            or a covariance that is not a symmetric positive semi-definite matrix over
            known parameter names.
    """
    params = VesselParams.load(path)
    data = read_toml(path, "parameter file")
    sysid = data.get("sysid", {})
    if not isinstance(sysid, dict):
        raise ConfigError(f"parameter file {path}: [sysid] must be a table")
    gains = sysid.get("thrust_gains", [1.0, 1.0, 1.0, 1.0])
    if (not isinstance(gains, list) or len(gains) != 4
            or not all(is_number(g) and 0 < g <= 100 for g in gains)):
        raise ConfigError(f"parameter file {path}: [sysid] thrust_gains must be four positive numbers up to 100, "
                          f"got {gains!r}")
    names: tuple[str, ...] = ()
    cov = None
    table = sysid.get("covariance")
    g = [float(x) for x in gains]
    if table is not None:
        names, cov = _covariance(path, table)
        _check_spread(path, names, cov, params, g)
    return ParameterFile(params, (g[0], g[1], g[2], g[3]), names, cov, str(path))


def _check_spread(path: str | Path, names: tuple[str, ...], cov: np.ndarray, params: VesselParams,
                  gains: list[float]) -> None:
    """Refuse a covariance whose standard deviation exceeds :data:`MAX_RELATIVE_STD` times the value.

    Such a covariance says nothing is known about the parameter; drawn from, it
    gives boats of 1e150 kg whose replays are meaningless bands.
    """
    for k, name in enumerate(names):
        value = gains[int(name[1])] if name in ("g2", "g3", "g4") else float(getattr(params, name))
        std = math.sqrt(max(float(cov[k, k]), 0.0))
        if not std <= MAX_RELATIVE_STD * abs(value):
            raise ConfigError(f"parameter file {path}: [sysid.covariance] gives {name} a standard deviation of "
                              f"{std:.3g}, more than {MAX_RELATIVE_STD:g} times its value {value:.6g}; such a "
                              "parameter is not identified (identify it from a richer run, or remove the covariance)")


def _covariance(path: str | Path, table: object) -> tuple[tuple[str, ...], np.ndarray]:
    where = f"parameter file {path}: [sysid.covariance]"
    if not isinstance(table, dict) or set(table) != {"names", "matrix"}:
        raise ConfigError(f"{where} must hold exactly 'names' and 'matrix'")
    names = table["names"]
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names) or len(set(names)) != len(names):
        raise ConfigError(f"{where}: names must be a list of distinct parameter names")
    allowed = set(PARAM_NAMES) | {"g2", "g3", "g4"}
    unknown = sorted(set(names) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown parameter(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
    matrix = table["matrix"]
    if not isinstance(matrix, list) or not all(isinstance(row, list) and all(is_number(v) for v in row)
                                               for row in matrix):
        raise ConfigError(f"{where}: matrix must be a square table of finite numbers (true/false are not numbers)")
    try:
        cov = np.asarray(matrix, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(f"{where}: matrix must be a square table of numbers") from None
    n = len(names)
    if cov.shape != (n, n) or not np.all(np.isfinite(cov)):
        raise ConfigError(f"{where}: matrix must be a finite {n} x {n} table (one row per name), got shape "
                          f"{cov.shape}")
    scale = max(float(np.max(np.abs(cov))), 1e-300)
    if np.max(np.abs(cov - cov.T)) > 1e-9 * scale:
        raise ConfigError(f"{where}: matrix is not symmetric")
    if n and float(np.min(np.linalg.eigvalsh(0.5 * cov + 0.5 * cov.T))) < -1e-9 * scale:
        raise ConfigError(f"{where}: matrix is not positive semi-definite")
    return tuple(names), (0.5 * cov + 0.5 * cov.T)
