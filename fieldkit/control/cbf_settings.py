"""Settings of the robust HOCBF tube filter (:mod:`fieldkit.control.cbf`): a frozen, validated, TOML-loadable dataclass.

A settings file holds a ``[cbf]`` table with any of the fields of
:class:`CBFSettings`. Kept apart from the filter so that the filter's QP
(:mod:`fieldkit.control.cbf_qp`) and the filter both import it, and neither
the other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from fieldkit.config import COMPILE_MODES, SettingsCheck, TomlSettings
from fieldkit.model.params import VesselParams

__all__ = ["CBFSettings", "CBF_NORMS", "CBF_QP_SOLVERS", "PAPER_W_BAR", "PAPER_W_BAR_YAW"]

CBF_NORMS: tuple[str, ...] = ("unweighted", "acceleration")
CBF_QP_SOLVERS: tuple[str, ...] = ("compiled", "osqp")
#: w̄ of the paper scenario at scale 1 [m/s²] and its yaw counterpart [rad/s²]
#: (= fieldkit.sim.bounds.disturbance_bound(get_scenario("paper")); a test keeps them equal).
PAPER_W_BAR = 0.2113
PAPER_W_BAR_YAW = 0.0904


@dataclass(frozen=True)
class CBFSettings(TomlSettings):
    """Tuning of the tube filter.

    Attributes:
        c: Tube half-width [m].
        k: Gains of the linear class-K functions α_i(s) = k_i s, one per relative degree [1/s].
        w_bar: Bound of the translational disturbance acceleration [m/s²] (robust margin, eq. 21).
        w_bar_yaw: Bound of the yaw disturbance acceleration [rad/s²] (used only by barriers on the heading).
        norm: ``"unweighted"`` (the paper) or ``"acceleration"`` (see the module docstring).
        weights: Explicit QP weights W on f1..f4 (overrides ``norm``).
        slack_penalty: Factor on the smallest exact penalty bound ρ₀ = max(W)·4·f_max.
        relax_tol: Slack [N] above which a step counts as relaxed.
        eps: OSQP absolute/relative tolerance.
        compile: ``"auto"``, ``"always"`` or ``"never"`` (compile the barrier function with gcc).
        qp: ``"compiled"`` (barrier and QPs in one compiled call, exact; OSQP without a compiler or with
            ``compile = "never"``) or ``"osqp"`` (the reference).
        barrier: ``"auto"`` (the reference's exact path function when it has one, else the cross-track
            error), ``"sine-path"`` or ``"cross-track"``.
    """

    TOML_TABLE: ClassVar[str] = "cbf"

    c: float = 0.2
    k: tuple[float, ...] = (2.0, 2.0)
    w_bar: float = PAPER_W_BAR
    w_bar_yaw: float = PAPER_W_BAR_YAW
    norm: str = "unweighted"
    weights: tuple[float, ...] | None = None
    slack_penalty: float = 10.0
    relax_tol: float = 1e-5
    eps: float = 1e-7
    compile: str = "auto"
    barrier: str = "auto"
    qp: str = "compiled"

    def __post_init__(self) -> None:
        check = SettingsCheck(self, "cbf setting")
        check.positive("c", "slack_penalty", "relax_tol", "eps")
        check.non_negative("w_bar", "w_bar_yaw")
        check.vector("k", range(1, 5), "positive", must="hold 1 to 4 positive gains")
        check.choice("norm", CBF_NORMS)
        if self.weights is not None:
            check.vector("weights", 4, "positive", must="be 4 positive numbers")
        check.choice("compile", COMPILE_MODES)
        check.choice("barrier", ("auto", "sine-path", "cross-track"))
        check.choice("qp", CBF_QP_SOLVERS)

    def feasible_margin(self) -> float:
        """k₁·…·k_m·c: the largest robust margin both tube constraints can absorb at once."""
        return float(np.prod(self.k) * self.c)

    def qp_weights(self, params: VesselParams) -> np.ndarray:
        if self.weights is not None:
            return np.asarray(self.weights)
        if self.norm == "unweighted":
            return np.ones(4)
        w = np.array([1 / params.m11**2, 1 / params.m11**2, 1 / params.m22**2, 1 / params.m22**2])
        return w / w.min()
