"""Output-error refinement by trust-region-reflective least squares with variable projection.

Every fit segment ``s`` is simulated from its own initial velocity under the
logged thrust and its own constant environment: a body-frame bias force and
moment ``b_s`` (mean wind/wave load) and an inertial current ``c_s`` (which
acts through the current-relative velocity, as in the plant); the residual is
the weighted difference between simulated and measured ``u, v, r``. The
per-segment nuisances ``n_s = (u0, v0, r0, b_s, c_s)`` (8 per segment, 192 for
a 10-minute log) are eliminated inside the residual function (variable
projection): for a trial θ each segment's nuisance problem is solved by a few
damped Gauss–Newton steps (all segments at once, warm-started from a
first-order prediction), and the residual and Jacobian handed to
:func:`scipy.optimize.least_squares` are the projected ones,

    r̃ = r − J_n (J_nᵀ W J_n)⁺ J_nᵀ W r,    J̃ = J_θ − J_n (J_nᵀ W J_n)⁺ J_nᵀ W J_θ

(``W`` = robust-loss weights, identity for the linear loss; the Jacobian is
Kaufman's approximation, exact to first order). TRF then works on θ alone
(6–11 unknowns) with positivity bounds and ``x_scale="jac"``. Jacobians are
exact forward sensitivities from casadi AD (:mod:`fieldkit.sysid.segment_sim`).

Why these nuisances (seen on the excitation scenario): initial states fixed to
noisy measurements bias every parameter; without a per-segment bias the mean
wind/wave load does; without the current the heading-dependent drag of the
current through ``D (ν − ν_c)`` biases m22 and d22 (most on a run without sway
thrust) and the masses. ``scripts/bench_sysid.py`` measures the recovery.

Residual channels are weighted by the inverse RMS of their residual at the
starting point, so u, v and r count alike whatever their units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fieldkit.errors import SysidError
from fieldkit.sysid.prepare import Segments
from fieldkit.sysid.segment_sim import N_NUISANCE, SegmentBatch, SegmentSimulator

__all__ = ["OutputErrorFit", "fit_output_error", "LOSSES", "loss_weights"]

LOSSES: tuple[str, ...] = ("linear", "soft_l1", "huber", "cauchy", "arctan")


def loss_weights(loss: str, z: np.ndarray) -> np.ndarray:
    """``rho'(z)`` of scipy's robust losses at ``z = (r / f_scale)^2`` (IRLS weights)."""
    if loss == "linear":
        return np.ones_like(z)
    if loss == "soft_l1":
        return 1.0 / np.sqrt(1.0 + z)
    if loss == "huber":
        return np.where(z <= 1.0, 1.0, 1.0 / np.sqrt(np.maximum(z, 1.0)))
    if loss == "cauchy":
        return 1.0 / (1.0 + z)
    if loss == "arctan":
        return 1.0 / (1.0 + z * z)
    raise SysidError(f"unknown loss {loss!r}; choose one of: {', '.join(LOSSES)}")


def _rho(loss: str, z: np.ndarray) -> np.ndarray:
    if loss == "linear":
        return z
    if loss == "soft_l1":
        return 2.0 * (np.sqrt(1.0 + z) - 1.0)
    if loss == "huber":
        return np.where(z <= 1.0, z, 2.0 * np.sqrt(np.maximum(z, 1.0)) - 1.0)
    if loss == "cauchy":
        return np.log1p(z)
    return np.arctan(z)


@dataclass(frozen=True)
class OutputErrorFit:
    """Result of :func:`fit_output_error`.

    Attributes:
        theta: Fitted free parameters.
        nuisance: ``(nseg, 8)``: initial u, v, r, bias X, Y, N and current c_x, c_y per segment.
        residual: Weighted projected residuals ``(nseg, M)``, ``M = 3 (L + 1)``
            samples x (u, v, r), 0 where masked.
        jac: Projected Jacobian ``(nseg, ntheta, M)`` (0 where masked).
        irls: Robust-loss weights ``(nseg, M)`` (1 for the linear loss).
        channel_weight: Weights of u, v, r.
        active: ``least_squares`` active-bound mask per parameter.
        nfev, njev, inner_sims: Function / Jacobian evaluations, segment simulations.
        status, message: From ``least_squares``.
        backend: How the segments were simulated (compiled C or interpreter).
    """

    theta: np.ndarray
    nuisance: np.ndarray
    residual: np.ndarray
    jac: np.ndarray
    irls: np.ndarray
    channel_weight: np.ndarray
    active: np.ndarray
    nfev: int
    njev: int
    inner_sims: int
    status: int
    message: str
    backend: str = ""


def _pinv_solve(A: np.ndarray, B: np.ndarray, rcond: float = 1e-10) -> np.ndarray:
    """Batched ``A⁺ B`` for symmetric positive semi-definite ``A`` (segments whose environment is not
    separable, e.g. a current that looks like a bias when the heading hardly changes)."""
    d = np.sqrt(np.maximum(np.einsum("sii->si", A), 1e-300))
    As = A / (d[:, :, None] * d[:, None, :])
    lam, V = np.linalg.eigh(As)
    inv = np.where(lam > rcond * lam[:, -1:], 1.0 / np.where(lam > 0, lam, 1.0), 0.0)
    X = V @ (inv[..., None] * (V.transpose(0, 2, 1) @ (B / d[:, :, None])))
    return X / d[:, :, None]


class _Projected:
    """The residual function of θ with the per-segment nuisances projected out."""

    def __init__(self, seg: Segments, free: tuple[int, ...], p_full: np.ndarray, nuisance0: np.ndarray,
                 f_scale: float, substeps: int) -> None:
        self.seg, self.free, self.p_full = seg, free, np.asarray(p_full, float)
        self.sim = SegmentSimulator(free, substeps)
        self.sim_nuisance = SegmentSimulator((), substeps)
        self.batch = SegmentBatch(seg.F, seg.H)
        self.loss, self.f_scale = "linear", float(f_scale)
        self.mask = np.repeat(seg.mask[..., None], 3, axis=2).reshape(seg.count, -1)
        self.y = seg.y.reshape(seg.count, -1)
        self.psi0 = np.nan_to_num(seg.pose[:, 0, 2])  # an offset only turns the fitted current
        self.set_weights(np.ones(3))
        self.nuis = np.asarray(nuisance0, float).copy()
        self.nuis_initial = self.nuis.copy()
        self.ref: tuple[np.ndarray, np.ndarray] | None = None  # (theta, dn/dtheta) for warm starts
        self.cache: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray] | None] = {}
        self.sims = 0

    def set_weights(self, w: np.ndarray) -> None:
        self.w = np.asarray(w, float)
        self.wm = self.mask * np.tile(self.w, self.mask.shape[1] // 3)  # channel weights, 0 where masked
        self.cache, self.ref = {}, None

    def params(self, theta: np.ndarray) -> np.ndarray:
        p = self.p_full.copy()
        p[list(self.free)] = theta
        return p

    def _simulate(self, theta: np.ndarray, nuis: np.ndarray, full: bool = False
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Residuals ``R (nseg, M)``, sensitivities ``J (nseg, ncol, M)`` (M = 3 (L + 1)), cost per segment.

        ``full`` adds the sensitivities to θ (else only to the nuisances).
        """
        self.sims += 1
        z0 = np.column_stack([self.psi0, nuis[:, :3]])
        Z, S = (self.sim if full else self.sim_nuisance).run(z0, nuis[:, 3:], self.batch, self.params(theta))
        nseg, _, ncol, _ = S.shape
        R = (Z[..., 1:].reshape(nseg, -1) - self.y) * self.wm
        J = S[..., 1:].transpose(0, 2, 1, 3).reshape(nseg, ncol, -1)
        J *= self.wm[:, None, :]
        with np.errstate(over="ignore", invalid="ignore"):  # a diverged trial is rejected by its cost
            z = (R / self.f_scale) ** 2
            cost = 0.5 * np.sum(_rho(self.loss, z), axis=1)
        return R, J, cost, z

    def _normal(self, R: np.ndarray, J: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-segment normal matrices of the nuisances and the IRLS-weighted ``J_n``."""
        Jn = J[:, :N_NUISANCE]
        Jw = Jn if self.loss == "linear" else Jn * loss_weights(self.loss, z)[:, None, :]
        A = Jw @ Jn.transpose(0, 2, 1)
        g = (Jw @ R[..., None])[..., 0]
        return A, g, Jw

    def solve_nuisance(self, theta: np.ndarray, nuis: np.ndarray, max_iter: int = 20, rtol: float = 1e-9
                       ) -> np.ndarray:
        """Damped Gauss–Newton on every segment's nuisances (segments are independent).

        Stops when the predicted cost decrease of a full step is below ``rtol``
        of the cost: the projected residual returned by :meth:`evaluate` is then
        exact to second order in the remaining nuisance error.
        """
        R, J, cost, z = self._simulate(theta, nuis)
        for _ in range(max_iter):
            if not np.all(np.isfinite(cost)):
                break
            A, g, _ = self._normal(R, J, z)
            delta = -_pinv_solve(A, g[..., None])[..., 0]
            decrement = -0.5 * np.sum(g * delta, axis=1)
            todo = decrement > rtol * cost + 1e-300
            if decrement.sum() <= rtol * cost.sum() or not todo.any():
                break
            alpha = np.ones(len(nuis))
            for _ in range(8):
                trial = nuis + alpha[:, None] * delta
                R2, J2, cost2, z2 = self._simulate(theta, trial)
                better = todo & (cost2 <= cost + 1e-13 * cost)
                nuis = np.where(better[:, None], trial, nuis)
                R = np.where(better[:, None], R2, R)
                J = np.where(better[:, None, None], J2, J)
                z = np.where(better[:, None], z2, z)
                cost = np.where(better, cost2, cost)
                todo &= ~better
                if not todo.any():
                    break
                alpha[todo] *= 0.25
        return nuis

    def evaluate(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(Rp, Jp, omega)`` at θ: projected residual ``(nseg, M)``, Jacobian ``(nseg, ntheta, M)``, IRLS weights.

        ``None`` when the model cannot be simulated at θ.
        """
        key = np.asarray(theta, float).tobytes()
        if key in self.cache:
            return self.cache[key]
        # warm starts, best first: extrapolated along dn/dθ, the last good nuisances, the initial ones
        starts = [self.nuis, self.nuis_initial]
        if self.ref is not None:
            theta_ref, dn = self.ref
            starts.insert(0, self.nuis + dn @ (theta - theta_ref))
        for nuis0 in starts:
            nuis = self.solve_nuisance(theta, nuis0)
            R, J, _, z = self._simulate(theta, nuis, full=True)
            if np.all(np.isfinite(R)) and np.all(np.isfinite(J)):
                break
        out = None
        if np.all(np.isfinite(R)) and np.all(np.isfinite(J)):
            A, g, Jw = self._normal(R, J, z)
            Jn, Jt = J[:, :N_NUISANCE], J[:, N_NUISANCE:]
            coef = _pinv_solve(A, np.concatenate([g[..., None], Jw @ Jt.transpose(0, 2, 1)], axis=2))
            Rp = R - (coef[:, None, :, 0] @ Jn)[:, 0]
            Jp = Jt - coef[:, :, 1:].transpose(0, 2, 1) @ Jn  # (nseg, ntheta, M); 0 where masked as J is
            self.nuis = nuis - coef[:, :, 0]
            self.ref = (np.asarray(theta, float).copy(), -coef[:, :, 1:])
            omega = np.ones_like(Rp) if self.loss == "linear" else loss_weights(self.loss, (Rp / self.f_scale) ** 2)
            out = (Rp, Jp, omega)
        self.cache = {key: out}
        return out

    def for_scipy(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Residual vector and Jacobian handed to ``least_squares``.

        For the linear loss the projected system is first reduced by a QR
        factorisation (``r -> [Qᵀr, |r − QQᵀr|]``, ``J -> [R; 0]``): an exact
        orthogonal reduction that keeps the cost, gradient and Gauss–Newton
        matrix, so TRF works on ``p + 1`` rows instead of ~15 000. Robust losses
        act on single residuals and get the full vectors.
        """
        out = self.evaluate(theta)
        p = len(self.free)
        if out is None:
            return np.full(p + 1 if self.loss == "linear" else int(self.mask.sum()), np.inf), None
        Rp, Jp, _ = out
        r = Rp[self.mask]
        J = Jp.transpose(0, 2, 1)[self.mask]
        if self.loss != "linear":
            return r, J
        Q, Rf = np.linalg.qr(J)
        qr = Q.T @ r
        rest = np.sqrt(max(float(r @ r - qr @ qr), 0.0))
        return np.append(qr, rest), np.vstack([Rf, np.zeros((1, p))])


def fit_output_error(seg: Segments, theta0: np.ndarray, free: tuple[int, ...], p_full: np.ndarray,
                     nuisance0: np.ndarray, *, lower: np.ndarray, loss: str = "linear", f_scale: float = 1.0,
                     substeps: int = 1, max_nfev: int = 100) -> OutputErrorFit:
    """Fit θ (the entries ``free`` of the full parameter vector) by TRF with nuisances projected out."""
    from scipy.optimize import least_squares

    loss_weights(loss, np.zeros(1))  # validates the name
    prob = _Projected(seg, free, p_full, nuisance0, f_scale, substeps)
    theta0 = np.maximum(np.asarray(theta0, float), 10 * lower)
    # channel weights: inverse residual RMS at the start (unit weights, one nuisance step)
    nuis = prob.solve_nuisance(theta0, prob.nuis, max_iter=1)
    R0 = prob._simulate(theta0, nuis)[0]
    rms = np.sqrt(np.sum(R0.reshape(seg.count, -1, 3) ** 2, axis=(0, 1)) / max(int(seg.mask.sum()), 1))
    if not np.all(np.isfinite(rms)):
        raise SysidError("the model diverged at the equation-error starting point; the recording may not "
                         "contain a vessel under thrust (check the thrust mapping and units)")
    prob.nuis = nuis
    prob.set_weights(1.0 / np.maximum(rms, 1e-9 * max(rms.max(), 1e-12)))
    prob.loss = loss
    cache: dict[bytes, tuple[np.ndarray, np.ndarray | None]] = {}

    def scipy_pair(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        key = np.asarray(theta, float).tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = prob.for_scipy(theta)
        return cache[key]

    sol = least_squares(lambda th: scipy_pair(th)[0], theta0, jac=lambda th: scipy_pair(th)[1],
                        bounds=(lower, np.full_like(lower, np.inf)), method="trf", x_scale="jac", loss=loss,
                        f_scale=f_scale, ftol=1e-9, xtol=1e-9, gtol=1e-9, max_nfev=max_nfev)
    out = prob.evaluate(sol.x)
    if out is None:
        raise SysidError("the output-error fit diverged: the model could not simulate the recording with the "
                         "fitted parameters; check the thrust mapping and units")
    Rp, Jp, omega = out
    return OutputErrorFit(theta=sol.x.copy(), nuisance=prob.nuis.copy(), residual=Rp, jac=Jp, irls=omega,
                          channel_weight=prob.w.copy(), active=np.asarray(sol.active_mask).copy(),
                          nfev=int(sol.nfev), njev=int(sol.njev or 0), inner_sims=prob.sims,
                          status=int(sol.status), message=str(sol.message), backend=prob.sim.backend)
