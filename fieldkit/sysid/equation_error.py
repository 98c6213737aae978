"""Equation-error initial estimate: linear regression of the model on measured accelerations.

With ν̇ from :func:`~fieldkit.sysid.prepare.smooth_and_differentiate` the
model ``M ν̇ + C(ν) ν + D ν = B f + b_s`` (DESIGN §3, no current; ``b_s`` a
constant body-frame bias of segment ``s``) is linear in
``θ = (m11, m22, m33, d11, d22, d33)``::

    surge:  m11 u̇ − m22 v r + d11 u          = f1 + f2               + b1
    sway:   m22 v̇ + m11 u r + d22 v          = f3 + f4               + b2
    yaw:    m33 ṙ + (m22 − m11) u v + d33 r  = a_d/2 (f1 − f2) + b_d/2 (f3 − f4) + b3

The per-segment biases are removed by demeaning every equation within its
segment (Frisch–Waugh–Lovell), the three equations are weighted by the inverse
of their residual spread from a first unweighted pass, and θ is solved by
least squares. Noise in the regressors biases this estimate (errors in
variables, smoothing across thrust steps): it only starts the output-error fit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fieldkit.errors import SysidError
from fieldkit.sysid.prepare import Segments, smooth_and_differentiate

__all__ = ["EquationErrorEstimate", "equation_error"]


@dataclass(frozen=True)
class EquationErrorEstimate:
    """θ (six hydrodynamic parameters), bias per segment ``(nseg, 3)`` and residual spread per equation."""

    theta: np.ndarray
    bias: np.ndarray
    residual_std: np.ndarray
    rows: int


def _design(nu: np.ndarray, nudot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    u, v, r = nu[:, 0], nu[:, 1], nu[:, 2]
    ud, vd, rd = nudot[:, 0], nudot[:, 1], nudot[:, 2]
    z = np.zeros_like(u)
    surge = np.column_stack([ud, -v * r, z, u, z, z])
    sway = np.column_stack([u * r, vd, z, z, v, z])
    yaw = np.column_stack([-u * v, u * v, rd, z, z, r])
    return surge, sway, yaw


def equation_error(seg: Segments, a_d: float, b_d: float, gains: Sequence[float] = (1.0, 1.0, 1.0, 1.0),
                   window_s: float = 1.0) -> EquationErrorEstimate:
    """Equation-error estimate of θ on the fit segments (see the module docstring)."""
    nu, nudot, ok = smooth_and_differentiate(seg, window_s)
    g = np.asarray(gains, float)
    f = seg.F * g
    tau = np.stack([f[..., 0] + f[..., 1], f[..., 2] + f[..., 3],
                    a_d / 2 * (f[..., 0] - f[..., 1]) + b_d / 2 * (f[..., 2] - f[..., 3])], axis=-1)
    seg_id = np.broadcast_to(np.arange(seg.count)[:, None], ok.shape)[ok]
    A = _design(nu[ok], nudot[ok])
    y = tau[ok]
    counts = np.bincount(seg_id, minlength=seg.count).astype(float)
    safe = np.maximum(counts, 1.0)

    def demean(x: np.ndarray) -> np.ndarray:
        sums = np.zeros((seg.count,) + x.shape[1:])
        np.add.at(sums, seg_id, x)
        return x - (sums / (safe.reshape((-1,) + (1,) * (x.ndim - 1))))[seg_id]

    Ad = [demean(a) for a in A]
    yd = [demean(y[:, j]) for j in range(3)]
    weights = np.ones(3)
    theta = np.zeros(6)
    for _ in range(2):
        lhs = np.vstack([w * a for w, a in zip(weights, Ad)])
        rhs = np.concatenate([w * b for w, b in zip(weights, yd)])
        try:
            theta = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
        except np.linalg.LinAlgError as err:
            raise SysidError(f"the equation-error fit failed ({err}): the data do not determine the "
                             "parameters (too little excitation or non-finite samples)") from None
        resid = [b - a @ theta for a, b in zip(Ad, yd)]
        spread = np.array([np.std(e) for e in resid])
        weights = 1.0 / np.maximum(spread, 1e-12 * max(spread.max(), 1e-300))
    bias = np.zeros((seg.count, 3))
    for j in range(3):
        e = A[j] @ theta - y[:, j]
        np.add.at(bias[:, j], seg_id, e)
    bias /= safe[:, None]
    return EquationErrorEstimate(theta, bias, spread, int(ok.sum()))
