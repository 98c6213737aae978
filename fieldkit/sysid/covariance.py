"""Parameter covariance valid for autocorrelated residuals, and identifiability checks.

Output-error residuals under wind, waves and current are strongly
autocorrelated, so the textbook ``s² (JᵀJ)⁻¹`` (kept here as ``cov_iid`` for
comparison) comes out far too narrow. fieldkit uses a sandwich estimator with
the *segment* as the unit. With the projected Jacobian ``A_s`` (p x M) and
weighted residuals ``r_s`` of segment ``s`` (nuisances already profiled out),
``H = Σ_s A_s A_sᵀ`` and the score of a segment is

    g_s = A_s (I − P_s)^(−1/2) r_s,    P_s = A_sᵀ H⁻¹ A_s

— the "CR2" small-sample correction (Bell & McCaffrey): residuals of a
segment that pulled the fit towards itself are inflated by its leverage
(with 24 segments and 6 parameters the mean leverage is 1/4, which plain
cluster-robust errors ignore). It is evaluated in the p-dimensional range of
``A_s`` (thin SVD), never as an M x M matrix. Then

    cov = H⁻¹ Ω H⁻¹,   Ω = Σ_s g_s g_sᵀ + Σ_{l=1..L} (1 − l/(L+1)) Σ_s (g_s g_{s−l}ᵀ + g_{s−l} g_sᵀ)

with Newey–West weights across neighbouring segments of the same contiguous
run (the correlation that crosses segment boundaries). The 95 % interval of
parameter j uses Student's t with ``ν_j − 1`` degrees of freedom, ``ν_j`` the
effective number of segments (Satterthwaite, design-based: with
``w_sj = [H⁻¹ A_s A_sᵀ H⁻¹]_jj``, ``ν_j = (Σ_s w_sj)² / Σ_s w_sj²``; G when every
segment informs the parameter alike, fewer when a few segments carry it).

Newey–West lag 1 costs a little coverage in simulation, where the per-segment
nuisances absorb what is slow, but guards against slow disturbances that
outlive a segment in real data, so it is the default; ``scripts/bench_sysid.py``
measures the coverage of both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Covariance", "sandwich_covariance", "identifiability_warnings"]


@dataclass(frozen=True)
class Covariance:
    """Covariance of the fitted parameters.

    Attributes:
        cov: Newey–West segment sandwich (CR2 small-sample correction).
        cov_iid: Textbook ``s² H⁻¹`` (white-residual assumption), for comparison.
        hessian: Gauss–Newton matrix ``H``.
        dof: Degrees of freedom of each parameter's t quantile (effective segments − 1).
        t95: Two-sided 95 % t quantile of each parameter.
    """

    cov: np.ndarray
    cov_iid: np.ndarray
    hessian: np.ndarray
    dof: np.ndarray
    t95: np.ndarray

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.diag(self.cov), 0.0))

    @property
    def std_iid(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.diag(self.cov_iid), 0.0))

    @property
    def corr(self) -> np.ndarray:
        s = self.std
        with np.errstate(invalid="ignore", divide="ignore"):
            c = self.cov / np.outer(s, s)
        return np.where(np.isfinite(c), c, 0.0)


def sandwich_covariance(jac: np.ndarray, residual: np.ndarray, follows: np.ndarray, *,
                        weights: np.ndarray | None = None, n_nuisance: int = 0, n_obs: int | None = None,
                        lags: int = 1) -> Covariance:
    """Segment-clustered Newey–West covariance with the CR2 correction.

    Args:
        jac: Projected Jacobian per segment ``(G, p, M)`` (0 where masked).
        residual: Weighted residuals ``(G, M)`` (0 where masked).
        follows: ``(G,)``: segment ``s`` starts where ``s − 1`` ends.
        weights: Robust-loss (IRLS) weights ``(G, M)``; None for least squares.
        n_nuisance: Number of nuisance unknowns estimated with θ (for N − K).
        n_obs: Number of valid residuals N (default: all entries).
        lags: Newey–West lags (in segments).
    """
    from scipy.special import stdtrit  # Student t quantile (scipy.stats costs a second to import)

    G, p, _ = jac.shape
    sw = np.ones_like(residual) if weights is None else np.sqrt(weights)
    A = jac * sw[:, None, :]  # (G, p, M)
    r = residual * sw
    H = np.einsum("spm,sqm->pq", A, A)
    Hinv = np.linalg.pinv(H)
    # CR2: scores of the leverage-adjusted residuals (I - P_ss)^(-1/2) r_s, P_ss = A_sᵀ H⁻¹ A_s, computed in
    # the p-dimensional range of A_s: A_s = V Σ Uᵀ  ->  g_s = V Σ (I - K)^(-1/2) Uᵀ r_s, K = Σ Vᵀ H⁻¹ V Σ
    V, sig, Ut = np.linalg.svd(A, full_matrices=False)
    K = sig[:, :, None] * (V.transpose(0, 2, 1) @ Hinv @ V) * sig[:, None, :]
    lam, Q = np.linalg.eigh(np.eye(p) - K)
    root = Q @ (np.maximum(lam, 1e-6)[..., None] ** -0.5 * Q.transpose(0, 2, 1))
    g = (V * sig[:, None, :] @ root @ (Ut @ r[..., None]))[..., 0]
    omega = g.T @ g
    run_id = np.cumsum(~np.asarray(follows, bool))
    for lag in range(1, min(lags, G - 1) + 1):
        idx = np.flatnonzero(run_id[lag:] == run_id[:-lag]) + lag
        if idx.size:
            cross = g[idx].T @ g[idx - lag]
            omega += (1.0 - lag / (lags + 1.0)) * (cross + cross.T)
    n_res = int(n_obs) if n_obs is not None else residual.size
    k = p + n_nuisance
    cov = Hinv @ omega @ Hinv
    cov = 0.5 * (cov + cov.T)
    s2 = float(np.sum(r**2)) / max(n_res - k, 1)
    info = np.einsum("spm,sqm->spq", A, A)
    w = np.einsum("jp,spq,qj->sj", Hinv, info, Hinv)
    nu = np.sum(w, axis=0) ** 2 / np.maximum(np.sum(w**2, axis=0), 1e-300)
    dof = np.clip(nu - 1.0, 1.0, max(G - 1, 1))
    return Covariance(cov=cov, cov_iid=s2 * Hinv, hessian=H, dof=dof, t95=stdtrit(dof, 0.975))


def identifiability_warnings(names: tuple[str, ...], values: np.ndarray, cov: Covariance, *,
                             rel_std_limit: float = 0.1, cond_limit: float = 1e8,
                             corr_limit: float = 0.99) -> tuple[list[str], set[str]]:
    """Warnings about poorly identifiable parameters and the set of their names.

    A parameter is poorly identifiable when its relative standard error exceeds
    ``rel_std_limit`` or when it loads on a direction of the (scaled)
    Gauss–Newton matrix whose eigenvalue is ``cond_limit`` times smaller than
    the largest (the data cannot tell the combination apart).
    """
    warnings: list[str] = []
    weak: set[str] = set()
    H = cov.hessian
    d = np.sqrt(np.maximum(np.diag(H), 1e-300))
    Hs = H / np.outer(d, d)
    lam, vec = np.linalg.eigh(Hs)
    cond = float(lam[-1] / max(lam[0], 1e-300))
    if cond > cond_limit:
        small = lam < lam[-1] / cond_limit
        loaded = sorted({names[i] for j in np.flatnonzero(small) for i in np.flatnonzero(np.abs(vec[:, j]) > 0.3)})
        weak.update(loaded)
        warnings.append(f"ill-conditioned problem (condition number {cond:.2g}): the run does not excite "
                        f"{', '.join(loaded)} independently; they are not identifiable from this recording")
    rel = cov.std / np.maximum(np.abs(values), 1e-300)
    poor = [n for n, r in zip(names, rel) if not np.isfinite(r) or r > rel_std_limit]
    if poor:
        weak.update(poor)
        detail = ", ".join(f"{n} (±{100 * r:.0f} %)" for n, r in zip(names, rel) if n in poor)
        warnings.append(f"poorly identifiable from this run: {detail}; excite the corresponding motion more "
                        "(longer holds, stronger thrust in that axis) before trusting these values")
    corr = cov.corr
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            if abs(corr[i, j]) > corr_limit:
                warnings.append(f"{names[i]} and {names[j]} are strongly correlated ({corr[i, j]:+.3f}): "
                                "the data determine a combination of them better than each one")
    return warnings, weak
