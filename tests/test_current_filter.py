"""The current's Kalman filter and RTS smoother (written out in floats) against the textbook matrix form."""

from __future__ import annotations

import numpy as np
import pytest

from fieldkit.replay.current import kalman_rts


def _matrix_form(H: np.ndarray, y: np.ndarray, r: tuple[float, float], q: float, p0: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Kalman filter and Rauch–Tung–Striebel smoother of a random walk, as a textbook writes them."""
    n = len(y)
    R, Q, eye = np.diag(r), q * np.eye(2), np.eye(2)
    xf, Pf = np.zeros((n, 2)), np.zeros((n, 2, 2))
    x, P = np.zeros(2), p0 * np.eye(2)
    for k in range(n):
        if k:
            P = P + Q
        S = H[k] @ P @ H[k].T + R
        K = P @ H[k].T @ np.linalg.inv(S)
        x = x + K @ (y[k] - H[k] @ x)
        P = (eye - K @ H[k]) @ P
        xf[k], Pf[k] = x, P
    xs, Ps = xf.copy(), Pf.copy()
    for k in range(n - 2, -1, -1):
        pred = Pf[k] + Q
        G = Pf[k] @ np.linalg.inv(pred)
        xs[k] = xf[k] + G @ (xs[k + 1] - xf[k])
        Ps[k] = Pf[k] + G @ (Ps[k + 1] - pred) @ G.T
    return xs, np.stack([Ps[:, 0, 0], Ps[:, 1, 1]], axis=1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_written_out_filter_equals_the_matrix_form(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 400
    # H as the current enters the force: a damping scale, a rotation by the heading, yaw-rate couplings
    psi = np.cumsum(rng.normal(0, 0.05, n))
    d = np.array([[rng.uniform(2, 8), rng.normal(0, 2)], [rng.normal(0, 2), rng.uniform(4, 12)]])
    rot_t = np.stack([np.stack([np.cos(psi), np.sin(psi)], 1), np.stack([-np.sin(psi), np.cos(psi)], 1)], 1)
    H = np.einsum("ij,njk->nik", d, rot_t) + rng.normal(0, 0.3, (n, 2, 2))
    truth = np.cumsum(rng.normal(0, 0.01, (n, 2)), axis=0) + [0.2, -0.1]
    y = np.einsum("nij,nj->ni", H, truth) + rng.normal(0, 0.5, (n, 2))
    r, q, p0 = (0.25, 0.4), 1e-4, 0.09
    xs, ps = kalman_rts(H, y, r, q, p0)
    xs_ref, ps_ref = _matrix_form(H, y, r, q, p0)
    assert xs.shape == (n, 2) and ps.shape == (n, 2)
    np.testing.assert_allclose(xs, xs_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(ps, ps_ref, rtol=1e-9, atol=1e-15)
    # and it is a smoother: the estimate is closer to the truth than the prior, its variance below the prior's
    assert np.sqrt(np.mean((xs - truth) ** 2)) < 0.5 * np.sqrt(np.mean(truth**2))
    assert np.all(ps < p0) and np.all(ps > 0)


def test_one_sample_is_the_filter_update_alone() -> None:
    H = np.array([[[2.0, 0.5], [-0.3, 4.0]]])
    y = np.array([[1.0, -2.0]])
    xs, ps = kalman_rts(H, y, (0.5, 0.2), 1e-3, 0.09)
    xs_ref, ps_ref = _matrix_form(H, y, (0.5, 0.2), 1e-3, 0.09)
    np.testing.assert_allclose(xs, xs_ref, rtol=1e-12)
    np.testing.assert_allclose(ps, ps_ref, rtol=1e-12)
