"""The reconstructed disturbance against a truth computed without any of fieldkit's code.

A boat under constant thrust turns through more than 360° while a constant
force pushes it in the *inertial* frame. The run is integrated here with a
plain RK4 of the model of DESIGN §3 (written out below, not fieldkit's
simulator, rotation or Coriolis helpers), so the expected answer is known in
closed form: the constant in the inertial frame, and that constant rotated by
the logged heading in the body frame, a force that sweeps every direction of
the hull. A transposed rotation anywhere between the body-frame τ̂ and the
stored inertial table, or between that table and the counterfactual boat's
body frame, turns the constant into a vector circling at twice the yaw angle
and fails these tests; passing estimate and truth through the same rotation
(as the simulator-truth tests do) cannot see it.

Only the public entry points are used: :func:`fieldkit.replay.reconstruct_disturbance`
(inputs: a recording; output: inertial ``X, Y, N``) and the simulator's
:class:`~fieldkit.sim.loop.TableDisturbance` (inertial table in, body-frame
force of a given heading out).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from fieldkit.recording.recording import Recording
from fieldkit.replay import reconstruct_disturbance
from fieldkit.sim.loop import TableDisturbance

# the paper's boat (DESIGN §3), written out: masses, damping, thruster geometry
M11, M22, M33, D11, D22, D33, A_D, B_D = 12.0, 24.0, 1.5, 6.0, 8.0, 1.35, 0.45, 0.90
FORCE_INERTIAL = np.array([1.5, -1.0])   # N towards x/north and y/east, constant
MOMENT = 0.1                             # N m, constant
DT, SUBSTEPS, DURATION = 0.1, 20, 45.0   # 10 Hz log, RK4 at 200 Hz


def _xdot(x: np.ndarray, f: np.ndarray) -> np.ndarray:
    """ẋ of the 3-DOF model with the constant inertial force rotated into the body frame by ψ."""
    _, _, psi, u, v, r = x
    c, s = math.cos(psi), math.sin(psi)
    fx, fy = FORCE_INERTIAL
    xe, ye = c * fx + s * fy, -s * fx + c * fy           # Rᵀ(ψ) F: inertial -> body
    tx = f[0] + f[1] + xe
    ty = f[2] + f[3] + ye
    tn = A_D / 2 * (f[0] - f[1]) + B_D / 2 * (f[2] - f[3]) + MOMENT
    return np.array([c * u - s * v, s * u + c * v, r,
                     (tx + M22 * v * r - D11 * u) / M11,
                     (ty - M11 * u * r - D22 * v) / M22,
                     (tn - (M22 - M11) * u * v - D33 * r) / M33])


@pytest.fixture(scope="module")
def turning_run():
    """The logged run (state, held thrust, a 10 Hz IMU at the body origin) and the headings it went through."""
    n = int(round(DURATION / DT)) + 1
    t = np.arange(n) * DT
    # f1 > f2: a steady yaw moment (a full turn in about 30 s); the sway thrusters vary so the
    # reconstruction has a command to take out, not only a constant
    f = np.stack([np.full(n, 2.0), np.zeros(n), 0.6 * np.sin(0.5 * t), 0.4 * np.cos(0.3 * t)], axis=1)
    x = np.zeros((n, 6))
    x[0, 2] = 0.3
    acc = np.zeros((n, 2))
    h = DT / SUBSTEPS
    for k in range(n):
        xd = _xdot(x[k], f[k])  # the IMU stamped at t_k feels the command that starts there
        u, v, r = x[k, 3:]
        acc[k] = xd[3] - r * v, xd[4] + r * u
        if k == n - 1:
            break
        y = x[k].copy()
        for _ in range(SUBSTEPS):
            k1 = _xdot(y, f[k])
            k2 = _xdot(y + h / 2 * k1, f[k])
            k3 = _xdot(y + h / 2 * k2, f[k])
            k4 = _xdot(y + h * k3, f[k])
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x[k + 1] = y
    psi_unwrapped = x[:, 2].copy()
    x[:, 2] = (x[:, 2] + math.pi) % (2 * math.pi) - math.pi  # logged heading wrapped, as an odometry topic has it
    idx = pd.Index(t, name="t_s")
    rec = Recording({
        "state": pd.DataFrame(x, index=idx, columns=["x", "y", "psi", "u", "v", "r"]),
        "thrust": pd.DataFrame(f, index=idx, columns=["f1", "f2", "f3", "f4"]),
        "imu": pd.DataFrame({"wz": x[:, 5], "ax": acc[:, 0], "ay": acc[:, 1]}, index=idx),
    })
    return rec, psi_unwrapped


def _body_truth(psi: np.ndarray) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    fx, fy = FORCE_INERTIAL
    return np.stack([c * fx + s * fy, -s * fx + c * fy], axis=1)


def test_the_run_turns_through_more_than_360_degrees(turning_run):
    """The premise: the body-frame truth sweeps every direction, so any rotation error shows."""
    _, psi = turning_run
    assert psi[-1] - psi[0] > 2 * math.pi + 1.0
    body = _body_truth(psi)
    assert body[:, 0].min() < -1.7 and body[:, 0].max() > 1.7 and body[:, 1].min() < -1.7 and body[:, 1].max() > 1.7


@pytest.mark.parametrize("use_imu", [True, False], ids=["imu+odometry", "odometry"])
def test_constant_inertial_force_is_reconstructed_in_both_frames(turning_run, use_imu):
    rec, psi = turning_run
    tau = reconstruct_disturbance(rec, use_imu=use_imu)
    assert tau.attrs["method"] == ("imu+odometry" if use_imu else "odometry")
    np.testing.assert_allclose(tau.index.to_numpy(), np.arange(len(psi)) * DT, atol=1e-9)
    inner = slice(10, -10)  # the first and last second: the differentiator's one-sided ends
    got = tau[["X", "Y", "N"]].to_numpy()[inner]
    want = np.array([*FORCE_INERTIAL, MOMENT])
    err = got - want
    print(f"{tau.attrs['method']}: max |error| X {abs(err[:, 0]).max():.4f} N, Y {abs(err[:, 1]).max():.4f} N, "
          f"N {abs(err[:, 2]).max():.4f} N m")
    # inertial frame: the constant, to 3 % of its 1.8 N at every sample (a transposed rotation: up to 3.6 N off)
    np.testing.assert_allclose(got[:, :2], np.broadcast_to(FORCE_INERTIAL, got[:, :2].shape), atol=0.05)
    np.testing.assert_allclose(got[:, 2], MOMENT, atol=0.01)
    # body frame: the inertial answer turned by the logged heading is the analytically rotated constant
    c, s = np.cos(psi[inner]), np.sin(psi[inner])
    body = np.stack([c * got[:, 0] + s * got[:, 1], -s * got[:, 0] + c * got[:, 1]], axis=1)
    np.testing.assert_allclose(body, _body_truth(psi[inner]), atol=0.05)


def test_the_counterfactual_boat_meets_the_rotated_constant_in_its_body_frame(turning_run):
    """The stored inertial table, re-applied by the simulator at a heading, is Rᵀ(ψ)F there (any heading)."""
    rec, psi = turning_run
    tau = reconstruct_disturbance(rec)
    t = tau.index.to_numpy()
    source = TableDisturbance(t, tau[["X", "Y", "N"]].to_numpy(), DT, len(t))
    headings = np.linspace(-math.pi, math.pi, 37)
    k = len(t) // 2
    got = np.array([source.step(k, DT, float(h), 0.0, 0.0)[1] for h in headings])
    want = _body_truth(headings)
    np.testing.assert_allclose(got[:, :2], want, atol=0.05)
    np.testing.assert_allclose(got[:, 2], MOMENT, atol=0.01)
    assert source.step(k, DT, 0.0, 0.0, 0.0)[0] == (0.0, 0.0, 0.0)  # no current: it is lumped into the force
