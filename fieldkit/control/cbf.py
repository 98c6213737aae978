"""The robust HOCBF tube filter (DESIGN §4, paper eqs. 20–24) around any controller.

``CBFFilter(inner=mpc)`` asks the inner controller for its thrust f_in and
returns the thrust closest to it that keeps the boat in the tube |h| ≤ c
around the reference path::

    min ½‖f − f_in‖²_W + ρ·Σδ_i + ½ε‖δ‖²
    s.t. a_i(x) + G_i(x) f + δ_i ≥ margin_i(x),  δ_i ≥ 0,  −f_max ≤ f ≤ f_max   (i = 1, 2)

with the two HOCBF constraints of :mod:`fieldkit.control.barriers` (rows
scaled to unit ‖G_i‖, so δ is in newtons). The slack makes every step
feasible; ρ is an exact penalty (larger than any multiplier the box allows),
so δ = 0 whenever the hard QP is feasible. A step with δ > ``relax_tol`` is
*relaxed*: it is not a CBF step (the filter then acts as a hard cross-track
controller whose output ignores c and w̄); every one is counted and its
status is ``"relaxed"``, and results with more than 1 % relaxed steps are
flagged by the CLI. The QPs are solved exactly in compiled C with the barrier
(:mod:`fieldkit.control.cbf_qp`; OSQP the reference and the fallback).

W is the identity (the paper, default) or, with ``norm = "acceleration"``,
diag(1/m11², 1/m11², 1/m22², 1/m22²) normalised to a smallest entry of 1 —
diag(4, 4, 1, 1) for the paper's boat — which penalises the acceleration each
thruster's correction produces equally: surge is twice as light as sway, so
an unweighted correction leaks into surge.

Defaults (not in the paper; DESIGN §4, README "Controllers"): c = 0.2 m,
k₁ = k₂ = 2 1/s (ψ₁ and b decay no faster than e^{−2t}, well inside the
controller's 10 Hz), w̄ = the paper scenario's largest disturbance
acceleration at scale 1 (:func:`fieldkit.sim.bounds.disturbance_bound`; the
CLI derives it for the scenario and scale being run). The robust tube is
feasible while ‖∂ψ₁/∂ν‖·w̄ ≤ k₁k₂c = 0.8 m/s²; with ‖∂ψ₁/∂ν‖ ≤ √2 on the sine
that holds up to scale ≈ 2.6.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from fieldkit.config import COMPILE_MODES, SettingsCheck, TomlSettings
from fieldkit.control.base import check_state
from fieldkit.model.params import VesselParams

if TYPE_CHECKING:
    from fieldkit.control.base import Controller
    from fieldkit.control.cbf_qp import TubeQP

__all__ = ["CBFSettings", "CBFFilter", "CBF_NORMS", "CBF_QP_SOLVERS", "PAPER_W_BAR", "PAPER_W_BAR_YAW"]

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


class CBFFilter:
    """Robust HOCBF tube filter around ``inner`` (any controller).

    The barrier follows the reference of the first step (the exact path
    function of a :class:`~fieldkit.sim.reference.SineReference`, else the
    cross-track error); pass ``barrier`` to choose. ``info`` of a step: the
    inner controller's, plus ``status`` ("ok", "relaxed" or the inner
    status), ``solve_ms`` (inner + filter), ``inner_ms``, ``qp_ms`` (barrier
    evaluation + QP), ``relaxed``, ``slack`` [N], ``barrier`` (min(b₁, b₂) at
    the sampled state [m]), ``correction`` ‖f − f_in‖ [N], ``relaxed_steps``.
    """

    def __init__(self, inner: Controller, params: VesselParams | None = None, settings: CBFSettings | None = None,
                 barrier: Any = None, name: str | None = None, cache_dir: Path | None = None) -> None:
        self.inner = inner
        self.params = params or getattr(inner, "params", None) or VesselParams()
        self.settings = settings or CBFSettings()
        self.name = name or f"{inner.name}-cbf"
        self._barrier_given = barrier
        self._cache_dir = cache_dir
        self._qp: TubeQP | None = None
        self._ref: Any = None
        self.barrier: Any = None
        self.relative_degree: int | None = None
        self.reset()

    def reset(self) -> None:
        self.inner.reset()
        self.steps = 0
        self.relaxed_steps = 0
        if self._qp is not None:
            self._qp.reset()

    @property
    def relaxed_fraction(self) -> float:
        return self.relaxed_steps / self.steps if self.steps else 0.0

    def prepare(self, ref: Any) -> TubeQP:
        """Build (or load from the cache) the barrier function and the QP for ``ref``.

        Called by the first :meth:`step`; again only when a new reference
        needs another barrier (the sine's constants are part of its function).
        """
        from fieldkit.control.cbf_qp import TubeQP

        self._ref = ref
        barrier = self._barrier_given or _barrier_for(ref, self.settings.barrier)
        if self._qp is not None and barrier == self.barrier:
            return self._qp
        self._qp = TubeQP(barrier, self.params, self.settings, self._cache_dir)
        self.barrier = barrier
        self.relative_degree = self._qp.relative_degree
        return self._qp

    def step(self, t: float, x: ArrayLike, ref: Any) -> tuple[np.ndarray, dict[str, Any]]:
        start = time.perf_counter()
        x = check_state(x)
        qp = self.prepare(ref) if ref is not self._ref or self._qp is None else self._qp
        inner_start = time.perf_counter()
        f_in, info = self.inner.step(t, x, ref)
        qp_start = time.perf_counter()
        f, out = qp.filter(t, x, ref, np.asarray(f_in, dtype=float))
        end = time.perf_counter()
        self.steps += 1
        relaxed = out["relaxed"]
        if relaxed:
            self.relaxed_steps += 1
        inner_status = str(info.get("status", "ok"))
        if inner_status == "ok":
            status = "relaxed" if relaxed else "ok"
        else:
            status = f"relaxed; {inner_status}" if relaxed else inner_status
        return f, {**info, **out, "status": status, "inner_ms": (qp_start - inner_start) * 1e3,
                   "qp_ms": (end - qp_start) * 1e3, "solve_ms": (end - start) * 1e3,
                   "relaxed_steps": self.relaxed_steps}

def _barrier_for(ref: Any, kind: str) -> Any:
    from fieldkit.control.barriers import barrier_for

    return barrier_for(ref, kind)
