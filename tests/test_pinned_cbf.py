"""The robust HOCBF constraint (DESIGN §4, paper eqs. 20–21) pinned by hand and by finite differences.

For the paper's sine path h = y − sin(x) and the tube barrier b₁ = c − h,
ψ₁ = ḃ₁ + k₁ b₁ and the robust constraint is

    ψ̇₁ + k₂ ψ₁ − ‖diag(w̄, w̄, w̄_r) ∂ψ₁/∂ν‖ ≥ 0.

With ẋ = u cos ψ − v sin ψ and ẏ = u sin ψ + v cos ψ, ḃ₁ = cos(x) ẋ − ẏ, so
∂ψ₁/∂u = cos x cos ψ − sin ψ, ∂ψ₁/∂v = −cos x sin ψ − cos ψ, ∂ψ₁/∂r = 0,
whose norm is √(1 + cos² x): at x = 0 the margin is √2·w̄ and at x = π/2 it
is w̄ — the full norm, not half of it. Elsewhere the expected values come from central
finite differences of these scalar functions, never from the casadi graph
under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fieldkit.control.barriers import SinePathBarrier, build_hocbf
from fieldkit.control.base import HeldController
from fieldkit.control.cbf import CBFFilter, CBFSettings
from fieldkit.model.dynamics import VesselModel
from fieldkit.model.params import VesselParams
from fieldkit.sim.reference import SineReference

W_BAR, W_BAR_R, C, K1, K2 = 0.25, 0.4, 0.2, 2.0, 3.0


@pytest.fixture(scope="module")
def hocbf():
    fn, degree = build_hocbf(SinePathBarrier(SineReference()), VesselParams())
    return fn, degree


def _numbers(hocbf, x, w_bar=W_BAR, w_bar_r=W_BAR_R):
    fn, _ = hocbf
    const = np.concatenate([[C, w_bar, w_bar_r, K1, K2, 2.0, 2.0], VesselParams().to_vector()])
    a, G, margin, b = fn(np.asarray(x, float), np.zeros(0), const)
    return np.asarray(a).ravel(), np.asarray(G), np.asarray(margin).ravel(), np.asarray(b).ravel()


def _psi1(s, sign):
    """ψ₁ of b = c − sign·h by hand (sign +1: b₁, −1: b₂); position kinematics only."""
    x, y, psi, u, v = s[0], s[1], s[2], s[3], s[4]
    xd, yd = u * math.cos(psi) - v * math.sin(psi), u * math.sin(psi) + v * math.cos(psi)
    h, hdot = y - math.sin(x), yd - math.cos(x) * xd
    return -sign * hdot + K1 * (C - sign * h)


def _fd_margin(s, sign, w_bar=W_BAR, w_bar_r=W_BAR_R):
    eps = 1e-6
    grad = []
    for j in (3, 4, 5):
        e = np.zeros(6)
        e[j] = eps
        grad.append((_psi1(s + e, sign) - _psi1(s - e, sign)) / (2 * eps))
    return float(np.linalg.norm(np.array([w_bar, w_bar, w_bar_r]) * grad))


def _fd_constraint(s, f, sign):
    """ψ̇₁ + k₂ψ₁ along the numeric model, by a central difference in time."""
    model = VesselModel(VesselParams())
    eps = 1e-6
    xdot = model.ode(s, f)
    return (_psi1(s + eps * xdot, sign) - _psi1(s - eps * xdot, sign)) / (2 * eps) + K2 * _psi1(s, sign)


def test_relative_degree_is_two(hocbf):
    assert hocbf[1] == 2


@pytest.mark.parametrize("x,want", [
    ([0.0, 0.0, 0.0, 0.3, 0.1, 0.2], math.sqrt(2.0) * W_BAR),  # ∂ψ₁/∂(u, v) = (1, −1)
    ([math.pi / 2, 1.0, 0.0, 0.2, 0.0, 0.0], W_BAR),            # (0, −1)
    ([0.0, 0.0, math.pi / 2, 0.2, 0.0, 0.5], math.sqrt(2.0) * W_BAR),  # (−1, −1)
    ([math.pi / 3, 0.4, math.pi / 6, 0.1, 0.1, 0.0], math.sqrt(1.25) * W_BAR),  # (√3/4 − ½, −¼ − √3/2)
    ([math.pi, 0.0, 0.0, 0.0, 0.0, 0.0], math.sqrt(2.0) * W_BAR),  # (−1, −1)
])
def test_robust_margin_by_hand(hocbf, x, want):
    _, _, margin, _ = _numbers(hocbf, x)
    np.testing.assert_allclose(margin, [want, want], rtol=1e-12, atol=1e-15)


def test_robust_margin_scales_with_w_bar_and_vanishes_without_it(hocbf):
    x = [0.7, 0.3, -0.4, 0.25, -0.05, 0.1]
    m1 = _numbers(hocbf, x, w_bar=0.1)[2]
    m2 = _numbers(hocbf, x, w_bar=0.3)[2]
    np.testing.assert_allclose(m2, 3.0 * m1, rtol=1e-12)
    np.testing.assert_allclose(_numbers(hocbf, x, w_bar=0.0)[2], 0.0, atol=1e-15)
    # the yaw bound does not enter a position barrier (∂ψ₁/∂r = 0)
    np.testing.assert_allclose(_numbers(hocbf, x, w_bar_r=5.0)[2], _numbers(hocbf, x, w_bar_r=0.0)[2], rtol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_margin_and_constraint_match_finite_differences(hocbf, seed):
    rng = np.random.default_rng(seed)
    s = np.concatenate([rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi, 1), rng.uniform(-0.4, 0.4, 3)])
    f = rng.uniform(-4, 4, 4)
    a, G, margin, b = _numbers(hocbf, s)
    h = s[1] - math.sin(s[0])
    np.testing.assert_allclose(b, [C - h, C + h], rtol=1e-12)
    for i, sign in enumerate((1.0, -1.0)):
        assert margin[i] == pytest.approx(_fd_margin(s, sign), rel=1e-6, abs=1e-9)
        assert a[i] + G[i] @ f == pytest.approx(_fd_constraint(s, f, sign), rel=1e-5, abs=1e-6)


def test_filter_enforces_the_full_margin():
    """The filtered thrust meets ψ̇₁ + k₂ψ₁ ≥ margin with the hand margin, at equality when it corrects."""
    settings = CBFSettings(c=C, k=(K1, K2), w_bar=W_BAR, w_bar_yaw=W_BAR_R)
    f_in = np.array([0.8, 0.6, -0.3, 0.2])
    # 0.1 m to the left of the path (h > 0, b₁ = 0.1 m) drifting further left at 0.1 m/s
    s = np.array([2.0, math.sin(2.0) + 0.1, 0.0, 0.1, 0.1, 0.0])
    assert _fd_constraint(s, f_in, 1.0) < 0.0  # the inner thrust alone breaks even the nominal constraint
    filt = CBFFilter(HeldController([0.0], [f_in], name="held"), settings=settings)
    f, info = filt.step(0.0, s, SineReference())
    assert info["status"] == "ok" and info["correction"] > 0.1
    margin = _fd_margin(s, 1.0)
    # active: the correction is the smallest that meets the full margin (a halved one would stop at margin / 2)
    assert _fd_constraint(s, f, 1.0) == pytest.approx(margin, abs=1e-4)
    assert _fd_constraint(s, f, -1.0) >= _fd_margin(s, -1.0) - 1e-6


def test_filter_corrects_where_only_the_robust_margin_is_violated():
    """A thrust that keeps the nominal constraint (≥ 0) but not the robust one (≥ margin) is changed."""
    ref = SineReference()
    f_in = np.array([0.8, 0.6, -0.3, 0.2])
    s = np.array([2.0, math.sin(2.0) + 0.12, 0.0, 0.1, 0.0, 0.0])
    margin = _fd_margin(s, 1.0)
    assert 0.0 < _fd_constraint(s, f_in, 1.0) < margin
    nominal = CBFFilter(HeldController([0.0], [f_in], name="held"),
                        settings=CBFSettings(c=C, k=(K1, K2), w_bar=0.0, w_bar_yaw=0.0))
    np.testing.assert_allclose(nominal.step(0.0, s, ref)[0], f_in, atol=1e-5)
    robust = CBFFilter(HeldController([0.0], [f_in], name="held"),
                       settings=CBFSettings(c=C, k=(K1, K2), w_bar=W_BAR, w_bar_yaw=W_BAR_R))
    f, info = robust.step(0.0, s, ref)
    assert info["correction"] > 0.1
    assert _fd_constraint(s, f, 1.0) == pytest.approx(margin, abs=1e-4)


class _HeadingBarrier:
    """h = ψ (a heading tube |ψ| ≤ c): its ψ₁ = ∓r + k₁(c ∓ ψ), so ∂ψ₁/∂ν = (0, 0, ∓1)."""

    name, n_theta = "heading", 0

    def residual(self, ca, x, theta):
        return x[2]

    def parameters(self, t, x, ref):
        return np.zeros(0)


def test_heading_barrier_margin_uses_the_yaw_bound():
    fn, degree = build_hocbf(_HeadingBarrier(), VesselParams())
    assert degree == 2  # ψ̈ = ṙ depends on the thrust
    const = np.concatenate([[C, W_BAR, W_BAR_R, K1, K2, 2.0, 2.0], VesselParams().to_vector()])
    a, G, margin, b = (np.asarray(v) for v in fn(np.array([0.0, 0.0, 0.05, 0.2, 0.0, 0.1]), np.zeros(0), const))
    np.testing.assert_allclose(margin.ravel(), [W_BAR_R, W_BAR_R], rtol=1e-12)
    np.testing.assert_allclose(b.ravel(), [C - 0.05, C + 0.05], rtol=1e-12)
    # ψ̇₁ + k₂ψ₁ for b₁ at f = 0: −ṙ − k₁r + k₂(−r + k₁(c − ψ)); ṙ = (m11 − m22) u v / m33 − d33 r / m33 = −0.09
    p = VesselParams()
    rdot = ((p.m11 - p.m22) * 0.2 * 0.0 - p.d33 * 0.1) / p.m33
    want = -rdot - K1 * 0.1 + K2 * (-0.1 + K1 * (C - 0.05))
    assert float(a.ravel()[0]) == pytest.approx(want, rel=1e-12)


class _Circle:
    """x = R sin(ωt), y = R(1 − cos ωt): anticlockwise (to the left) from the origin heading +x; κ = +1/R."""

    R, w = 4.0, 0.05

    def __init__(self, side: float = 1.0) -> None:
        self.side = side  # −1: the mirror image, a right turn (κ = −1/R)

    def state(self, t):
        t = np.atleast_1d(np.asarray(t, float))
        out = np.zeros((t.size, 6))
        out[:, 0], out[:, 1] = self.R * np.sin(self.w * t), self.side * self.R * (1 - np.cos(self.w * t))
        out[:, 2] = self.side * self.w * t
        return out

    def velocity(self, t):
        t = np.atleast_1d(np.asarray(t, float))
        return np.stack([self.R * self.w * np.cos(self.w * t), self.side * self.R * self.w * np.sin(self.w * t)],
                        axis=1)


def test_cross_track_barrier_on_a_circle_by_hand():
    import casadi as ca

    from fieldkit.control.barriers import CrossTrackBarrier

    barrier, ref = CrossTrackBarrier(), _Circle()
    # the boat 0.3 m inside the circle (to the left of the path) at the point reached at t = 10.3 s, a point of
    # the 0.05 s search grid around t = 12 s (12 − 34·0.05)
    t_ref = 10.3
    p0 = ref.state(t_ref)[0, :2]
    normal = np.array([-math.sin(ref.w * t_ref), math.cos(ref.w * t_ref)])
    x = np.array([*(p0 + 0.3 * normal), 0.0, 0.2, 0.0, 0.0])
    theta = barrier.parameters(12.0, x, ref)  # searched within ±5 s of t = 12 s
    np.testing.assert_allclose(theta[:2], p0, atol=1e-9)
    assert theta[2] == pytest.approx(ref.w * t_ref, abs=1e-9)  # path heading: the tangent at that point
    assert theta[3] == pytest.approx(1.0 / ref.R, rel=1e-3)  # curvature +1/R (a left turn)
    # h = n·d − ½κ(t·d)²: 0.3 m along the normal, nothing along the tangent -> h = +0.3 (left is positive)
    h = float(barrier.residual(ca, ca.DM(x), ca.DM(theta)))
    assert h == pytest.approx(0.3, abs=2e-3)
    # a point 1 m ahead along the tangent and on the path's second-order approximation has h = 0
    tan = np.array([math.cos(theta[2]), math.sin(theta[2])])
    nrm = np.array([-math.sin(theta[2]), math.cos(theta[2])])
    on = theta[:2] + 3.0 * tan + 0.5 * theta[3] * 3.0**2 * nrm  # 3 m ahead: the quadratic term is 4.5κ
    assert float(barrier.residual(ca, ca.DM([*on, 0, 0, 0, 0]), ca.DM(theta))) == pytest.approx(0.0, abs=1e-12)
    # the curvature is clipped to ±curvature_max, on a left and on a right turn
    tight = CrossTrackBarrier(curvature_max=0.1)
    assert tight.parameters(12.0, x, ref)[3] == pytest.approx(0.1)
    right = _Circle(side=-1.0)  # y = −4(1 − cos ωt): clockwise, κ = −1/4
    xr = np.array([*right.state(t_ref)[0, :2], 0.0, 0.2, 0.0, 0.0])
    assert barrier.parameters(12.0, xr, right)[3] == pytest.approx(-0.25, rel=1e-3)
    assert tight.parameters(12.0, xr, right)[3] == pytest.approx(-0.1)


def test_cross_track_search_starts_at_time_zero():
    from fieldkit.control.barriers import CrossTrackBarrier

    ref = _Circle()
    # at t = 0.5 s the boat sits where the circle would have been at t = −1 s: the search window is clipped
    # at 0, so the closest reference point is the start (0, 0) itself, not a point from before the run
    x = np.array([*ref.state(-1.0)[0, :2], 0.0, 0.2, 0.0, 0.0])
    theta = CrossTrackBarrier().parameters(0.5, x, ref)
    # the first grid point at or after t = 0 (x = R sin(ωτ) ≥ 0 only for τ ≥ 0; one 0.05 s step is 0.01 m)
    assert 0.0 <= theta[0] <= 0.0101 and abs(theta[1]) < 1e-4


def test_cross_track_search_is_limited_to_five_seconds_either_side():
    from fieldkit.control.barriers import CrossTrackBarrier

    ref = _Circle()
    # the boat sits on the point of t = 17.5 s, but at t = 12 s only 7..17 s is searched: the closest point
    # in the window is its edge, t = 17 s
    x = np.array([*ref.state(17.5)[0, :2], 0.0, 0.2, 0.0, 0.0])
    theta = CrossTrackBarrier().parameters(12.0, x, ref)
    np.testing.assert_allclose(theta[:2], ref.state(17.0)[0, :2], atol=1e-9)


def test_cross_track_reference_at_rest_uses_its_heading():
    from fieldkit.control.barriers import CrossTrackBarrier

    class _Still:
        def state(self, t):
            t = np.atleast_1d(np.asarray(t, float))
            out = np.zeros((t.size, 6))
            out[:, 0], out[:, 1], out[:, 2] = 3.0, -1.0, 0.7 + 0.0 * t  # (NaN if asked at no time)
            return out

        def velocity(self, t):
            return np.zeros((np.atleast_1d(t).size, 2))

    theta = CrossTrackBarrier().parameters(20.0, np.array([3.5, -1.0, 0.0, 0.0, 0.0, 0.0]), _Still())
    np.testing.assert_allclose(theta, [3.0, -1.0, 0.7, 0.0], atol=1e-12)  # the line through it along ψ = 0.7


def test_cross_track_margin_uses_theta():
    from fieldkit.control.barriers import CrossTrackBarrier

    fn, degree = build_hocbf(CrossTrackBarrier(), VesselParams())
    assert degree == 2
    const = np.concatenate([[C, W_BAR, W_BAR_R, K1, K2, 2.0, 2.0], VesselParams().to_vector()])
    # straight path (κ = 0) along heading θ: h = n·d, ψ₁ = −ḣ + k₁(c − h) with ḣ = n·(ẋ, ẏ), so
    # ∂ψ₁/∂(u, v) = −n·R(ψ)e_{u,v}: its norm is 1 for any θ, ψ -> margin = w̄; b = c ∓ h
    for th in (0.0, 0.7, -2.0):
        theta = np.array([1.0, 2.0, th, 0.0])
        x = np.array([1.5, 2.5, 0.4, 0.2, 0.1, 0.0])
        a, G, margin, b = (np.asarray(v).ravel() for v in fn(x, theta, const))
        h = -math.sin(th) * 0.5 + math.cos(th) * 0.5
        np.testing.assert_allclose(b, [C - h, C + h], rtol=1e-12)
        np.testing.assert_allclose(margin, [W_BAR, W_BAR], rtol=1e-12)


def test_build_hocbf_errors_name_the_problem():
    from fieldkit.errors import ConfigError, ControllerError

    with pytest.raises(ConfigError, match=r"^barrier 'sine-path' has relative degree 2 but only 1 class-K gain\(s\) "
                                          r"k are set$"):
        build_hocbf(SinePathBarrier(SineReference()), VesselParams(), n_gains=1)

    class _Constant:
        name, n_theta = "constant", 0

        def residual(self, ca, x, theta):
            return 0.0 * x[0] + 1.0

    with pytest.raises(ControllerError, match=r"^barrier 'constant' does not depend on the thrust up to order 4: "
                                              r"it cannot be enforced$"):
        build_hocbf(_Constant(), VesselParams())
