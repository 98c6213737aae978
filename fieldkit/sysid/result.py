"""The frozen result of :func:`fieldkit.sysid.identify`."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from fieldkit.jsonutil import json_safe
from fieldkit.model.params import VesselParams
from fieldkit.sysid.validation import Validation

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["ParamEstimate", "FitResult", "check_parameter_target"]


@dataclass(frozen=True)
class ParamEstimate:
    """One fitted parameter.

    Attributes:
        name: Parameter name (``m11`` … ``d33``, ``a_d``, ``b_d``, ``g2`` … ``g4``).
        value: Estimate.
        std: Standard error (Newey–West segment sandwich).
        ci95: 95 % confidence interval (Student t, ``dof`` degrees of freedom).
        initial: Equation-error (or prior) starting value.
        std_iid: Textbook white-residual standard error, for comparison.
        at_bound: The estimate sits on its lower bound.
        dof: Degrees of freedom of the interval's t quantile.
    """

    name: str
    value: float
    std: float
    ci95: tuple[float, float]
    initial: float
    std_iid: float
    at_bound: bool = False
    dof: float = math.inf

    @property
    def rel_std(self) -> float:
        return self.std / abs(self.value) if self.value else math.inf

    def to_dict(self) -> dict[str, Any]:
        return json_safe({"value": self.value, "std": self.std, "ci95": list(self.ci95)})


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class FitResult:
    """Identified parameters with uncertainty, validation and warnings.

    Attributes:
        params: The identified :class:`VesselParams` (unfitted entries from the base parameters).
        estimates: One :class:`ParamEstimate` per fitted parameter.
        cov: Covariance of the fitted parameters (read-only array).
        corr: Correlation matrix (read-only array).
        thrust_gains: Delivered/commanded gain of f1..f4 (all 1 unless fitted; g1 is the reference).
        validation: Metrics on the held-back part of the run, or None.
        warnings: What a user should know before trusting the numbers.
        poorly_identifiable: Parameters this run cannot pin down (weak excitation,
            ill-conditioning or a large relative standard error).
        info: Fit diagnostics (segments, samples, evaluations, timing, backend, …).
    """

    params: VesselParams
    estimates: tuple[ParamEstimate, ...]
    cov: np.ndarray
    corr: np.ndarray
    thrust_gains: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    validation: Validation | None = None
    warnings: tuple[str, ...] = ()
    poorly_identifiable: tuple[str, ...] = ()
    info: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "cov", _readonly(self.cov))
        object.__setattr__(self, "corr", _readonly(self.corr))
        object.__setattr__(self, "estimates", tuple(self.estimates))
        object.__setattr__(self, "warnings", tuple(self.warnings))
        object.__setattr__(self, "poorly_identifiable", tuple(self.poorly_identifiable))
        object.__setattr__(self, "info", MappingProxyType(dict(self.info)))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.estimates)

    def estimate(self, name: str) -> ParamEstimate:
        for e in self.estimates:
            if e.name == name:
                return e
        raise KeyError(f"{name!r} was not fitted (fitted: {', '.join(self.names)})")

    def __getitem__(self, name: str) -> ParamEstimate:
        return self.estimate(name)

    def to_pandas(self) -> pd.DataFrame:
        """One row per fitted parameter: value, std, ci95_lo, ci95_hi, rel_std, initial, std_iid, at_bound, dof."""
        import pandas as pd

        rows = [{"value": e.value, "std": e.std, "ci95_lo": e.ci95[0], "ci95_hi": e.ci95[1], "rel_std": e.rel_std,
                 "initial": e.initial, "std_iid": e.std_iid, "at_bound": e.at_bound, "dof": e.dof}
                for e in self.estimates]
        return pd.DataFrame(rows, index=pd.Index(self.names, name="param"))

    def to_dict(self) -> dict[str, Any]:
        """The JSON summary of ``fieldkit identify --json``."""
        validation = None
        if self.validation is not None:
            validation = {k: ({c: json_safe(x) for c, x in v.items()} if isinstance(v, dict) else json_safe(v))
                          for k, v in self.validation.to_dict().items()}
        return {"params": {e.name: e.to_dict() for e in self.estimates},
                "validation": validation,
                "warnings": list(self.warnings),
                "poorly_identifiable": list(self.poorly_identifiable),
                "thrust_gains": [json_safe(g) for g in self.thrust_gains],
                "fit": {k: json_safe(v) for k, v in self.info.items() if isinstance(v, (int, float, str, bool))}}

    def to_toml(self, source: str | None = None) -> str:
        """``[vessel]`` table (loadable by :meth:`VesselParams.load`) plus a ``[sysid]`` table of uncertainties.

        ``[sysid.covariance]`` holds the full covariance of the fitted
        parameters (``names`` in fit order, ``matrix``), from which
        ``fieldkit replay --ensemble`` draws parameter sets; thrust gains
        (delivered/commanded) are ``[sysid] thrust_gains``.
        """
        import tomli_w

        from fieldkit.safe_text import escape

        head = "identified by fieldkit sysid" + (f" from {escape(source)}" if source else "")  # one comment line
        sysid: dict[str, Any] = {
            "segments": int(self.info.get("segments", 0)),
            "thrust_gains": [float(g) for g in self.thrust_gains],
            "warnings": [w.replace("\n", " ") for w in self.warnings],
            "poorly_identifiable": list(self.poorly_identifiable),
            "std": {e.name: float(e.std) for e in self.estimates},
            "ci95": {e.name: [float(e.ci95[0]), float(e.ci95[1])] for e in self.estimates},
            "covariance": {"names": list(self.names), "matrix": np.asarray(self.cov, float).tolist()},
        }
        if self.validation is not None:
            v = self.validation
            sysid["validation"] = {"sim_mae_m": float(v.sim_mae_m), "baseline_sim_mae_m": float(v.baseline_sim_mae_m),
                                   **{f"nrmse_{k}": float(x) for k, x in v.nrmse.items()}}
        body = tomli_w.dumps({"vessel": self.params.as_dict(), "sysid": sysid})  # nan/inf are valid TOML
        return f"# {head}\n" + body

    def save(self, path: str | Path, source: str | None = None) -> Path:
        """Write :meth:`to_toml` to ``path``; ``simulate --params path`` then uses these parameters.

        The file is written under a temporary name and renamed, so an interrupted
        save leaves the previous file. An existing file is replaced only if it is
        a parameter file itself (see :func:`check_parameter_target`).
        """
        from fieldkit.config import write_text

        check_parameter_target(path)
        return write_text(path, self.to_toml(source), "parameter file")


def check_parameter_target(path: str | Path) -> Path:
    """Check that a parameter file may be written at ``path``: new, or an earlier parameter file.

    A file there that is not a TOML with a ``[vessel]`` table (a recording, an
    aligned table, someone's notes) is refused rather than overwritten.

    Raises:
        ConfigError: ``path`` is a directory, or an existing file that is not a parameter file.
    """
    from fieldkit.config import check_toml_target

    return check_toml_target(path, "parameter file", "vessel")
