"""Robust HOCBF tube filter: Lie derivatives by AD, pass-through, tube invariance, the paper's claim, relaxation.

The paper-scale comparisons are full 100 s runs of the paper scenario, run
once per session (module fixtures). Figures measured when this was written
(seed 0, 100 s): scale 1 — MPC MAE 0.202 m with |h| up to 0.38 m, MPC-CBF
0.181 m keeping |h| ≤ 0.165 m < c = 0.2 m, no relaxed step; scale 1.5 — MAE
(effort) MPC 0.297 m (99.8 N), MPC-CBF 0.252 m (104.7 N, −15 %, +5 %),
MPC-CBF weighted 0.176 m (103.6 N), |h| ≤ 0.15 m.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from fieldkit.control.barriers import CrossTrackBarrier, SinePathBarrier, build_hocbf
from fieldkit.control.base import HeldController
from fieldkit.control.cbf import PAPER_W_BAR, PAPER_W_BAR_YAW, CBFFilter, CBFSettings
from fieldkit.control.registry import make_controller
from fieldkit.errors import ConfigError
from fieldkit.metrics import controller_summary, tracking_metrics
from fieldkit.model.dynamics import VesselModel
from fieldkit.model.params import VesselParams
from fieldkit.sim import get_scenario, simulate
from fieldkit.sim.bounds import disturbance_bound
from fieldkit.sim.reference import SineReference, WaypointReference


def _run(name: str, scale: float, seed: int = 0, **kw):
    scenario = get_scenario("paper", scale)
    ctrl = make_controller(name, disturbance_bound=disturbance_bound(scenario), **kw)
    return ctrl, simulate(ctrl, scenario, seed=seed)


@pytest.fixture(scope="module")
def scale1():
    return _run("mpc-cbf", 1.0)


@pytest.fixture(scope="module")
def scale15():
    return {name: _run(name, 1.5) for name in ("mpc", "mpc-cbf", "mpc-cbf-weighted")}


def _hocbf_numbers(barrier, x, theta, f, settings: CBFSettings, params: VesselParams):
    import casadi as ca

    fn, degree = build_hocbf(barrier, params)
    const = np.concatenate([[settings.c, settings.w_bar, settings.w_bar_yaw], [2.0, 2.0, 2.0, 2.0],
                            params.to_vector()])
    a, G, margin, b = (np.asarray(v).ravel() if v.shape[1] == 1 else np.asarray(v)
                       for v in fn(x, theta, const))
    return degree, a + np.asarray(G) @ f, margin, b, ca


def test_relative_degree_and_lie_derivatives_match_finite_differences():
    """ψ̇₁ + k₂ψ₁ from AD equals a finite difference along the numeric model."""
    params, settings = VesselParams(), CBFSettings()
    model = VesselModel(params)
    ref = SineReference()
    barrier = SinePathBarrier(ref)
    x = np.array([1.3, 0.9, 0.3, 0.25, -0.05, 0.08])
    f = np.array([1.0, -0.5, 2.0, 0.7])
    degree, lhs, margin, b, _ = _hocbf_numbers(barrier, x, np.zeros(0), f, settings, params)
    assert degree == 2
    # robust margin ‖w̄ ∂ψ₁/∂(u, v)‖ = w̄ √(1 + cos² x) on h = y − sin x (by hand: ∂ψ₁/∂u = cos x cos ψ − sin ψ,
    # ∂ψ₁/∂v = −cos x sin ψ − cos ψ), the same for both barriers
    np.testing.assert_allclose(margin, settings.w_bar * np.sqrt(1 + np.cos(x[0]) ** 2), rtol=1e-12)

    def h(s):
        return s[1] - np.sin(s[0])

    def psi1(s):  # ḃ + k1 b for b1 = c - h, by finite differences of h along the model
        eps = 1e-6
        hdot = (h(s + eps * model.ode(s, f)) - h(s - eps * model.ode(s, f))) / (2 * eps)
        return -hdot + 2.0 * (settings.c - h(s))

    eps = 1e-5
    xdot = model.ode(x, f)
    dpsi = (psi1(x + eps * xdot) - psi1(x - eps * xdot)) / (2 * eps)
    np.testing.assert_allclose(lhs[0], dpsi + 2.0 * psi1(x), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(b, [settings.c - h(x), settings.c + h(x)])
    # the cross-track barrier of a time-parameterised path has relative degree 2 as well
    cross = CrossTrackBarrier()
    assert _hocbf_numbers(cross, x, np.array([0.0, 0.0, 0.0, 0.0]), f, settings, params)[0] == 2


def test_cross_track_parameters_and_sign():
    wp = WaypointReference(waypoints=((0.0, 0.0), (10.0, 0.0), (10.0, 5.0)), speed=0.2)
    barrier = CrossTrackBarrier()
    x = np.array([5.0, 0.1, 0.0, 0.2, 0.0, 0.0])
    theta = barrier.parameters(25.0, x, wp)
    np.testing.assert_allclose(theta, [5.0, 0.0, 0.0, 0.0], atol=1e-9)
    import casadi as ca

    assert float(barrier.residual(ca, ca.DM(x), ca.DM(theta))) == pytest.approx(0.1)  # left of +x is +y
    x2 = np.array([10.3, 2.0, 1.5, 0.2, 0.0, 0.0])  # on the northbound leg, 0.3 m to its right
    theta2 = barrier.parameters(60.0, x2, wp)
    assert theta2[2] == pytest.approx(np.pi / 2)
    assert float(barrier.residual(ca, ca.DM(x2), ca.DM(theta2))) == pytest.approx(-0.3)


def test_inactive_tube_returns_inner_thrust_unchanged():
    f_in = np.array([0.8, 0.6, -0.3, 0.2])
    inner = HeldController([0.0], [f_in], name="held")
    filt = CBFFilter(inner)
    ref = SineReference()
    # on the crest of the sine, moving along the path; then 5 cm off it, drifting back slowly
    for x in ([np.pi / 2, 1.0, 0.0, 0.2, 0.0, 0.0], [np.pi / 2 + 0.2, np.cos(0.2) + 0.05, -0.1, 0.2, -0.01, 0.0]):
        f, info = filt.step(0.0, np.array(x), ref)
        assert info["status"] == "ok" and not info["relaxed"]
        np.testing.assert_allclose(f, f_in, atol=1e-6)
    # a state about to leave the tube is corrected towards the path
    x_out = np.array([2.0, np.sin(2.0) + 0.19, 0.0, 0.0, 0.3, 0.0])
    f, info = filt.step(0.0, x_out, ref)
    assert info["correction"] > 0.1 and f[2] + f[3] < f_in[2] + f_in[3]


def test_paper_scale1_barriers_stay_nonnegative(scale1):
    ctrl, rec = scale1
    state = rec.table("state")
    h = state["y"] - np.sin(state["x"])
    c = ctrl.settings.c
    b1, b2 = c - h, c + h
    assert ctrl.relaxed_steps == 0
    assert (rec.table("controller")["status"] == "ok").all()
    assert b1.min() >= 0.0 and b2.min() >= 0.0
    assert ctrl.relative_degree == 2
    summary = controller_summary(rec)
    assert summary["relaxed_steps"] == 0 and summary["relaxed_flag"] is False
    assert summary["solve_ms"]["median"] > 0


def test_paper_scale15_cbf_beats_mpc(scale15):
    mae = {name: tracking_metrics(rec).mae_m for name, (_, rec) in scale15.items()}
    effort = {name: tracking_metrics(rec).effort_n for name, (_, rec) in scale15.items()}
    print("scale 1.5 MAE", mae, "effort", effort)
    assert mae["mpc-cbf"] < mae["mpc"]  # the paper's central claim
    assert mae["mpc-cbf-weighted"] < mae["mpc-cbf"]  # surge no longer absorbs the correction
    for name in ("mpc-cbf", "mpc-cbf-weighted"):
        assert scale15[name][0].relaxed_steps == 0


def test_infeasible_tube_relaxes_counts_and_never_crashes():
    scenario = get_scenario("paper", 2.0)
    settings = CBFSettings(c=0.02, w_bar=0.5)  # margin ~0.5-0.7 > k1 k2 c = 0.08: infeasible everywhere
    ctrl = make_controller("mpc-cbf", cbf_settings=settings)
    rec = simulate(ctrl, scenario, duration_s=10.0, seed=2)
    thrust = rec.table("thrust").to_numpy()
    assert np.all(np.isfinite(thrust))
    status = rec.table("controller")["status"]
    assert ctrl.relaxed_steps == (status == "relaxed").sum() > 0.5 * len(status)
    summary = controller_summary(rec)
    assert summary["relaxed_flag"] is True and summary["relaxed_fraction"] > 0.5


def test_disturbance_bound_derivation():
    paper = disturbance_bound(get_scenario("paper"))
    assert paper.w_bar == pytest.approx(PAPER_W_BAR, abs=1e-4)
    assert paper.w_bar_yaw == pytest.approx(PAPER_W_BAR_YAW, abs=1e-4)
    # every term scales linearly with the scale factor; calm water has none
    assert disturbance_bound(get_scenario("paper", 2.5)).w_bar == pytest.approx(2.5 * paper.w_bar)
    assert disturbance_bound(get_scenario("calm")).w_bar == 0.0
    # wave peak = 3 sigma of the filter output (+ drift); current 0.2 m/s through the damping
    assert paper.wave_force == pytest.approx(3 * 0.64 * 0.3 / np.sqrt(4 * 0.1 * 0.8) + 0.1)
    assert paper.current_speed == pytest.approx(0.2)
    # the robust tube stays feasible up to scale 2.5: max ||dpsi1/dnu|| = sqrt(2) on the sine
    assert np.sqrt(2) * 2.5 * paper.w_bar <= CBFSettings().feasible_margin()


@pytest.mark.parametrize("table, message", [
    ({"c": -0.1}, "c must be a positive number"),
    ({"k": []}, "k must hold 1 to 4 positive gains"),
    ({"norm": "l1"}, "norm must be one of"),
    ({"weights": [1, 1, 1]}, "weights must be 4 positive numbers"),
    ({"w_bar": -1}, r"w_bar must be a number in \[0, 1e\+09\], got -1"),
    ({"slack_penalty": 1e300}, r"slack_penalty must be a positive number up to 1e\+09, got 1e\+300"),
    ({"tube": 0.2}, "unknown key"),
])
def test_bad_cbf_settings(table, message):
    with pytest.raises(ConfigError, match=message):
        CBFSettings.from_mapping(table)


def test_weighted_norm_equalises_thruster_accelerations():
    w = CBFSettings(norm="acceleration").qp_weights(VesselParams())
    np.testing.assert_allclose(w, [4.0, 4.0, 1.0, 1.0])


def test_cross_track_filter_on_waypoints_keeps_tube():
    wp = WaypointReference(waypoints=((0.0, 0.0), (20.0, 0.0)), speed=0.2)
    scenario = get_scenario("paper", 1.0)
    ctrl = make_controller("mpc-cbf", disturbance_bound=disturbance_bound(scenario))
    rec = simulate(ctrl, scenario, duration_s=40.0, reference=wp, seed=1)
    assert isinstance(ctrl.barrier, CrossTrackBarrier)
    y = rec.table("state")["y"]
    assert np.abs(y).max() <= ctrl.settings.c and ctrl.relaxed_steps == 0
    plain = simulate(make_controller("mpc"), scenario, duration_s=40.0, reference=wp, seed=1)
    assert np.abs(plain.table("state")["y"]).max() > ctrl.settings.c  # without the filter the boat leaves it


def test_cli_json_reports_solve_times_and_relaxed_steps(code_cache):
    res = subprocess.run([sys.executable, "-m", "fieldkit", "simulate", "--controller", "mpc-cbf", "--duration",
                          "5", "--json"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["controller"] == "mpc-cbf"
    assert set(out["solve_ms"]) == {"median", "p95"} and out["solve_ms"]["median"] > 0
    assert out["relaxed_steps"] == 0 and out["relaxed_flag"] is False and out["failed_solves"] == 0


def test_direct_osqp_calls_match_public_wrapper(monkeypatch):
    import fieldkit.control.cbf_qp as cbf_qp

    f_in = np.array([0.8, 0.6, -0.3, 0.2])
    ref = SineReference()
    states = [np.array([2.0, np.sin(2.0) + 0.19, 0.0, 0.0, 0.3, 0.0]), np.array([np.pi / 2, 1.0, 0.0, 0.2, 0.0, 0.0])]
    outputs = {}
    for fast in (True, False):
        monkeypatch.setattr(cbf_qp, "_FAST_OSQP", fast)
        filt = CBFFilter(HeldController([0.0], [f_in]))
        outputs[fast] = [filt.step(0.0, x, ref)[0] for x in states]
    for a, b in zip(outputs[True], outputs[False]):
        np.testing.assert_allclose(a, b, atol=1e-9)
    assert np.abs(outputs[True][0] - f_in).max() > 0.1  # the first state is an active one
