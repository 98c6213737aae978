"""The current as a velocity: a slowly varying current and a residual force, split from the lumped τ̂.

The plant feels the current through the current-relative velocity
ν_r = ν − ν_c (DESIGN §3), so a counterfactual boat that moves differently
feels it differently: as a velocity, not as the force the logged boat felt.
The lumped reconstruction (:mod:`fieldkit.replay.reconstruct`) sees

    τ̂ = τ_res + D ν_c + C(ν)ν − C(ν − ν_c)(ν − ν_c),   ν_c = R(ψ)ᵀ V_c,

with V_c the inertial current and τ_res the waves and wind. Linearised in
ν_c, the current enters τ̂ through H(ψ, ν) V_c, H = (D + ∂(C(ν)ν)/∂ν)[:, :2]
R(ψ)ᵀ — known at every sample from the log. V_c is estimated by a linear
Kalman filter and Rauch–Tung–Striebel smoother (a few lines of numpy: two
states, the surge and sway force per sample, so no library is needed) with V_c a
random walk whose process noise gives the estimate a time constant of
:data:`TIME_CONSTANT_S`, and the wave and gust part of τ̂ as measurement
noise (its level estimated from τ̂'s fast part). The residual force is then
taken **exactly** (not linearised): τ_res = τ̂ − [D ν_c + C(ν)ν −
C(ν − ν_c)(ν − ν_c)] at the smoothed V_c, so a replay of the logged
controller along the logged track meets exactly the force it met.

**What it cannot do.** A steady wind and a steady current push the same
way; they are told apart only by how their effect turns with the heading,
weakly on a path that turns by ±45°. The slow part of τ̂ is therefore
attributed to the current ("current-equivalent"): for the counterfactual the
split matters only at second order (the Coriolis coupling and the heading
dependence of D ν_c), and the replay along the logged track is exact either
way. A current that changes faster than the time constant stays in the
residual force.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from fieldkit.model.params import VesselParams
from fieldkit.replay.inertial import coriolis_force

__all__ = ["split_current", "kalman_rts", "with_current", "current_summary", "TIME_CONSTANT_S", "PRIOR_SPEED_MPS"]

#: Time constant of the smoothed current estimate [s].
TIME_CONSTANT_S = 20.0
#: Prior standard deviation of the current speed per axis [m/s].
PRIOR_SPEED_MPS = 0.3


def _h_matrices(nu: np.ndarray, psi: np.ndarray, p: VesselParams) -> np.ndarray:
    """H_k (n, 3, 2): how an inertial current (uc, vc) enters the lumped body-frame force, to first order."""
    u, v, r = nu[:, 0], nu[:, 1], nu[:, 2]
    n = len(u)
    jac = np.zeros((n, 3, 2))  # (D + dC(nu)nu/dnu)[:, :2]
    jac[:, 0, 0] = p.d11
    jac[:, 0, 1] = -p.m22 * r
    jac[:, 1, 0] = p.m11 * r
    jac[:, 1, 1] = p.d22
    jac[:, 2, 0] = (p.m22 - p.m11) * v
    jac[:, 2, 1] = (p.m22 - p.m11) * u
    c, s = np.cos(psi), np.sin(psi)
    rot_t = np.stack([np.stack([c, s], axis=1), np.stack([-s, c], axis=1)], axis=1)  # R(psi)^T, (n, 2, 2)
    return np.einsum("nij,njk->nik", jac, rot_t)


def split_current(tau: pd.DataFrame, table: pd.DataFrame, params: VesselParams,
                  time_constant_s: float = TIME_CONSTANT_S) -> pd.DataFrame:
    """The lumped inertial τ̂ split into an inertial current ``uc, vc`` [m/s] and a residual ``X, Y, N``.

    Args:
        tau: The lumped reconstruction (inertial ``X, Y, N``, indexed like ``table``).
        table: The logged table (``psi, u, v, r``) the reconstruction was made from.
        params: The model the reconstruction used.
        time_constant_s: Time constant of the current estimate [s].

    Returns:
        A DataFrame with ``X, Y, N`` (residual force, inertial), ``uc, vc`` and their
        posterior standard deviations ``uc_std, vc_std``; ``attrs`` carry the mean current.
    """
    from fieldkit.replay.filters import savgol_filter

    psi = np.unwrap(table["psi"].to_numpy(float))
    nu = table[["u", "v", "r"]].to_numpy(float)
    t = table.index.to_numpy(float)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.1
    c, s = np.cos(psi), np.sin(psi)
    inertial = tau[["X", "Y", "N"]].to_numpy(float)
    body = np.stack([c * inertial[:, 0] + s * inertial[:, 1], -s * inertial[:, 0] + c * inertial[:, 1],
                     inertial[:, 2]], axis=1)
    # surge and sway only: in yaw the current enters through (m22 - m11)(u v_c + v u_c - u_c v_c), whose
    # quadratic term is not small against the linear one at river speeds (it biased the estimate by 30 %)
    H = _h_matrices(nu, psi, params)[:, :2, :]
    w = int(round(4.0 / dt)) | 1
    fast = body - (savgol_filter(body, w, 2, axis=0) if len(body) > w else body.mean(axis=0))
    R = np.diag(np.maximum(np.var(fast[:, :2], axis=0), 1e-6))
    gain = max(params.d11, params.d22)
    steps = max(time_constant_s / dt, 1.0)
    q = float(np.mean(np.diag(R))) / (gain * steps) ** 2
    xs, ps = kalman_rts(H, body[:, :2], (float(R[0, 0]), float(R[1, 1])), q, PRIOR_SPEED_MPS**2)
    n = len(t)
    nu_c = np.stack([c * xs[:, 0] + s * xs[:, 1], -s * xs[:, 0] + c * xs[:, 1], np.zeros(n)], axis=1)
    D = np.array([params.d11, params.d22, params.d33])
    current_force = D * nu_c + coriolis_force(nu, params) - coriolis_force(nu - nu_c, params)
    res = body - current_force
    out = pd.DataFrame({"X": c * res[:, 0] - s * res[:, 1], "Y": s * res[:, 0] + c * res[:, 1], "N": res[:, 2],
                        "uc": xs[:, 0], "vc": xs[:, 1], "uc_std": np.sqrt(ps[:, 0]),
                        "vc_std": np.sqrt(ps[:, 1])}, index=tau.index)
    speed = np.hypot(xs[:, 0], xs[:, 1])
    out.attrs.update({"current_time_constant_s": float(time_constant_s),
                      "current_mean_mps": [float(np.mean(xs[:, 0])), float(np.mean(xs[:, 1]))],
                      "current_mean_speed_mps": float(np.mean(speed))})
    return out


def kalman_rts(H: np.ndarray, y: np.ndarray, r: tuple[float, float], q: float, p0: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """Kalman filter and Rauch–Tung–Striebel smoother of a 2-state random walk seen through ``H`` (n, 2, 2).

    x_k = x_{k-1} + w_k, w ~ N(0, q I); y_k = H_k x_k + e_k, e ~ N(0, diag(r)); x_0 ~ N(0, p0 I).
    Returns the smoothed states (n, 2) and the diagonals of their covariances (n, 2).

    The 2 × 2 algebra is written out in Python floats (a thousand samples in milliseconds: NumPy's call
    overhead on 2 × 2 arrays made the same recursion ten times slower); ``tests/test_current_filter.py``
    checks it against the textbook matrix form.
    """
    n = len(y)
    hs, ys = H.reshape(n, 4).tolist(), y.tolist()
    r0, r1 = r
    xf: list[tuple[float, float]] = []
    pf: list[tuple[float, float, float, float]] = []
    x0 = x1 = 0.0
    p00, p01, p10, p11 = p0, 0.0, 0.0, p0
    for k in range(n):  # filter: P <- P + Q; K = P Hᵀ S⁻¹; x <- x + K (y - H x); P <- P - K H P
        if k:
            p00 += q
            p11 += q
        h00, h01, h10, h11 = hs[k]
        a00, a01 = h00 * p00 + h01 * p10, h00 * p01 + h01 * p11  # A = H P
        a10, a11 = h10 * p00 + h11 * p10, h10 * p01 + h11 * p11
        s00, s01 = a00 * h00 + a01 * h01 + r0, a00 * h10 + a01 * h11  # S = A Hᵀ + R
        s10, s11 = a10 * h00 + a11 * h01, a10 * h10 + a11 * h11 + r1
        det = s00 * s11 - s01 * s10
        k00, k10 = (s11 * a00 - s01 * a10) / det, (s11 * a01 - s01 * a11) / det  # K = (S⁻¹ A)ᵀ
        k01, k11 = (s00 * a10 - s10 * a00) / det, (s00 * a11 - s10 * a01) / det
        e0 = ys[k][0] - (h00 * x0 + h01 * x1)
        e1 = ys[k][1] - (h10 * x0 + h11 * x1)
        x0, x1 = x0 + k00 * e0 + k01 * e1, x1 + k10 * e0 + k11 * e1
        p00, p01, p10, p11 = (p00 - (k00 * a00 + k01 * a10), p01 - (k00 * a01 + k01 * a11),
                              p10 - (k10 * a00 + k11 * a10), p11 - (k10 * a01 + k11 * a11))
        xf.append((x0, x1))
        pf.append((p00, p01, p10, p11))
    xs, ps = [(0.0, 0.0)] * n, [(0.0, 0.0, 0.0, 0.0)] * n
    xs[-1], ps[-1] = xf[-1], pf[-1]
    for k in range(n - 2, -1, -1):  # smoother: G = Pf (Pf + Q)⁻¹; x <- xf + G (xs' - xf); P <- Pf + G (Ps' - Pf - Q) Gᵀ
        f00, f01, f10, f11 = pf[k]
        d00, d11 = f00 + q, f11 + q
        det = d00 * d11 - f01 * f10
        g00, g01 = (f00 * d11 - f01 * f10) / det, (f01 * d00 - f00 * f01) / det
        g10, g11 = (f10 * d11 - f11 * f10) / det, (f11 * d00 - f10 * f01) / det
        fx0, fx1 = xf[k]
        nx0, nx1 = xs[k + 1]
        xs[k] = (fx0 + g00 * (nx0 - fx0) + g01 * (nx1 - fx1), fx1 + g10 * (nx0 - fx0) + g11 * (nx1 - fx1))
        n00, n01, n10, n11 = ps[k + 1]
        b00, b01, b10, b11 = n00 - d00, n01 - f01, n10 - f10, n11 - d11  # Ps' - (Pf + Q)
        c00, c01 = g00 * b00 + g01 * b10, g00 * b01 + g01 * b11  # C = G B
        c10, c11 = g10 * b00 + g11 * b10, g10 * b01 + g11 * b11
        ps[k] = (f00 + c00 * g00 + c01 * g01, f01 + c00 * g10 + c01 * g11,  # Pf + C Gᵀ
                 f10 + c10 * g00 + c11 * g01, f11 + c10 * g10 + c11 * g11)
    p_all = np.array(ps, float).reshape(n, 4)
    return np.array(xs, float).reshape(n, 2), p_all[:, [0, 3]]


def with_current(tau: pd.DataFrame, split: pd.DataFrame, rec: Any, tab: pd.DataFrame) -> pd.DataFrame:
    """The lumped τ̂ with the current estimate (``uc, vc``), the residual force and, when known, the true current."""
    out = tau.copy()
    out[["uc", "vc", "uc_std", "vc_std"]] = split[["uc", "vc", "uc_std", "vc_std"]].to_numpy()
    out[["X_res", "Y_res", "N_res"]] = split[["X", "Y", "N"]].to_numpy()
    if rec.has("disturbance") and {"uc", "vc"} <= set(rec.table("disturbance").columns):
        d = rec.table("disturbance")
        t = tab.index.to_numpy(float)
        for c in ("uc", "vc"):
            out[f"{c}_true"] = np.interp(t, d.index.to_numpy(float), d[c].to_numpy(float))
    out.attrs.update(tau.attrs)
    out.attrs.update(split.attrs)
    return out


def current_summary(tau: pd.DataFrame) -> dict[str, Any]:
    """Mean estimated current and, against a known one, the RMS error after the first 20 s."""
    out: dict[str, Any] = {"mean_mps": [float(tau["uc"].mean()), float(tau["vc"].mean())],
                           "time_constant_s": tau.attrs.get("current_time_constant_s")}
    if "uc_true" in tau.columns:
        keep = tau.index.to_numpy(float) >= float(tau.index[0]) + 20.0
        err = np.hypot(tau["uc"] - tau["uc_true"], tau["vc"] - tau["vc_true"]).to_numpy()[keep]
        ref = np.hypot(tau["uc_true"], tau["vc_true"]).to_numpy()[keep]
        if keep.any():
            out["rms_error_mps"] = float(np.sqrt(np.mean(err**2)))
            out["rms_error_rel"] = float(np.sqrt(np.mean(err**2)) / max(np.sqrt(np.mean(ref**2)), 1e-12))
    return out
