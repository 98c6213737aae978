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

Defaults (not in the paper; DESIGN §4, docs/controllers.md): c = 0.2 m,
k₁ = k₂ = 2 1/s (ψ₁ and b decay no faster than e^{−2t}, well inside the
controller's 10 Hz), w̄ = the paper scenario's largest disturbance
acceleration at scale 1 (:func:`fieldkit.sim.bounds.disturbance_bound`; the
CLI derives it for the scenario and scale being run). The robust tube is
feasible while ‖∂ψ₁/∂ν‖·w̄ ≤ k₁k₂c = 0.8 m/s²; with ‖∂ψ₁/∂ν‖ ≤ √2 on the sine
that holds up to scale ≈ 2.6.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from fieldkit.control.base import check_state
from fieldkit.control.cbf_settings import CBF_NORMS, CBF_QP_SOLVERS, PAPER_W_BAR, PAPER_W_BAR_YAW, CBFSettings
from fieldkit.model.params import VesselParams

if TYPE_CHECKING:
    from fieldkit.control.base import Controller
    from fieldkit.control.cbf_qp import TubeQP

__all__ = ["CBFSettings", "CBFFilter", "CBF_NORMS", "CBF_QP_SOLVERS", "PAPER_W_BAR", "PAPER_W_BAR_YAW"]

class CBFFilter:
    """Robust HOCBF tube filter around ``inner`` (any controller).

    The barrier follows the reference of the first step (the exact path
    function of a :class:`~fieldkit.sim.reference.SineReference`, else the
    cross-track error); pass ``barrier`` to choose. ``info`` of a step: the
    inner controller's, plus ``status`` ("ok", "relaxed" or the inner
    status), ``solve_ms`` (inner + filter), ``inner_ms``, ``qp_ms`` (barrier
    evaluation + QP), ``relaxed``, ``slack`` [N], ``barrier`` (min(b₁, b₂) at
    the sampled state [m]), ``correction`` ‖f − f_in‖ [N], ``relaxed_steps``.

    ``f_max`` is the thrust bound of the QP: the one the registry resolved for
    the inner NMPC (default: the inner controller's ``f_max``, else the vessel's).
    """

    def __init__(self, inner: Controller, params: VesselParams | None = None, settings: CBFSettings | None = None,
                 barrier: Any = None, name: str | None = None, cache_dir: Path | None = None,
                 f_max: float | None = None) -> None:
        self.inner = inner
        self.params = params or getattr(inner, "params", None) or VesselParams()
        inner_bound = getattr(inner, "f_max", None)
        self.f_max = float(f_max if f_max is not None else inner_bound if inner_bound is not None else self.params.f_max)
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
        self._qp = TubeQP(barrier, self.params, self.settings, self._cache_dir, f_max=self.f_max)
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
        return f, self.record(info, out, qp_start - inner_start, end - qp_start, end - start)

    def record(self, info: dict[str, Any], out: dict[str, Any], inner_s: float, qp_s: float, total_s: float
               ) -> dict[str, Any]:
        """Count a filtered step and its ``info`` from the inner controller's and the QP's (times in seconds).

        The one definition of a step's status, for :meth:`step` and the batch (:mod:`.batch`).
        """
        self.steps += 1
        relaxed = out["relaxed"]
        if relaxed:
            self.relaxed_steps += 1
        inner_status = str(info.get("status", "ok"))
        if inner_status == "ok":
            status = "relaxed" if relaxed else "ok"
        else:
            status = f"relaxed; {inner_status}" if relaxed else inner_status
        return {**info, **out, "status": status, "inner_ms": inner_s * 1e3, "qp_ms": qp_s * 1e3,
                "solve_ms": total_s * 1e3, "relaxed_steps": self.relaxed_steps}

def _barrier_for(ref: Any, kind: str) -> Any:
    from fieldkit.control.barriers import barrier_for

    return barrier_for(ref, kind)
