"""Physics of the vessel model (DESIGN §3)."""

import math

import numpy as np
import pytest

from fieldkit.errors import ConfigError
from fieldkit.model import VesselModel, VesselParams, casadi_ode, casadi_rk4, thrust_matrix, wrap_angle
from fieldkit.model.frames import enu_to_internal, internal_to_enu


def run(model, x, f, seconds, h=0.01):
    for _ in range(int(round(seconds / h))):
        x = model.step(x, f, h)
    return x


def test_constant_surge_thrust_reaches_2F_over_d11():
    p = VesselParams()
    F = 1.5
    x = run(VesselModel(p), np.zeros(6), [F, F, 0, 0], 30.0)
    assert x[3] == pytest.approx(2 * F / p.d11, rel=1e-6)
    assert abs(x[4]) < 1e-12 and abs(x[5]) < 1e-12
    assert x[0] > 0  # moves forward (north) at psi = 0


def test_yaw_step_time_constant_is_m33_over_d33():
    p = VesselParams()
    m = VesselModel(p)
    dn = 0.3  # f1 - f2 differential gives N = a_d/2 (f1 - f2)
    f = [dn, -dn, 0, 0]
    r_ss = p.a_d * dn / p.d33
    tau = p.m33 / p.d33
    n = 111
    x = run(m, np.zeros(6), f, n * 0.01)
    assert x[5] == pytest.approx(r_ss * (1 - math.exp(-n * 0.01 / tau)), rel=1e-6)
    x = run(m, x, f, 10 * tau)
    assert x[5] == pytest.approx(r_ss, rel=1e-4)


def test_zero_input_keeps_boat_still():
    x0 = np.array([3.0, -2.0, 0.7, 0, 0, 0])
    np.testing.assert_array_equal(run(VesselModel(), x0, [0, 0, 0, 0], 5.0), x0)


def test_thrust_is_saturated():
    p = VesselParams(f_max=2.0)
    m = VesselModel(p)
    a = run(m, np.zeros(6), [10, 10, 0, 0], 1.0)
    b = run(m, np.zeros(6), [2, 2, 0, 0], 1.0)
    np.testing.assert_array_equal(a, b)


def test_current_relative_damping():
    """With a current and no thrust the boat drifts to the current velocity."""
    m = VesselModel()
    x = np.zeros(6)
    for _ in range(6000):
        x = m.step(x, [0, 0, 0, 0], 0.01, nu_c=(0.1, 0.05, 0.0))
    assert x[3] == pytest.approx(0.1, abs=1e-6) and x[4] == pytest.approx(0.05, abs=1e-6)


def test_numeric_step_equals_casadi_definition():
    rng = np.random.default_rng(3)
    m = VesselModel()
    p = VesselParams().to_vector()
    rk4, ode = casadi_rk4(), casadi_ode()
    for _ in range(20):
        x, f = rng.normal(size=6), rng.uniform(-5, 5, 4)
        nu_c, tau = rng.normal(scale=0.1, size=3), rng.normal(size=3)
        ref = np.asarray(rk4(x, f, p, nu_c, tau, 0.05)).ravel()
        np.testing.assert_allclose(m.step(x, f, 0.05, nu_c, tau), ref, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(m.ode(x, f, nu_c, tau), np.asarray(ode(x, f, p, nu_c, tau)).ravel(), atol=1e-13)
    X, F = rng.normal(size=(7, 6)), rng.uniform(-5, 5, (7, 4))
    batch = m.step_batch(X, F, 0.05)
    for k in range(7):
        np.testing.assert_allclose(batch[k], m.step(X[k], F[k], 0.05), atol=1e-13)


def test_ode_matches_matrix_form():
    """M nu_dot + C(nu) nu + D nu = B f, written with the matrices of DESIGN §3."""
    p = VesselParams()
    rng = np.random.default_rng(0)
    x, f = rng.normal(size=6), rng.uniform(-3, 3, 4)
    u, v, r = x[3:]
    M = np.diag([p.m11, p.m22, p.m33])
    D = np.diag([p.d11, p.d22, p.d33])
    C = np.array([[0, 0, -p.m22 * v], [0, 0, p.m11 * u], [p.m22 * v, -p.m11 * u, 0]])
    B = np.array([[1, 1, 0, 0], [0, 0, 1, 1], [p.a_d / 2, -p.a_d / 2, p.b_d / 2, -p.b_d / 2]])
    nu_dot = np.linalg.solve(M, B @ f - C @ x[3:] - D @ x[3:])
    np.testing.assert_allclose(thrust_matrix(p), B, rtol=0, atol=0)
    np.testing.assert_allclose(VesselModel(p).ode(x, f)[3:], nu_dot, atol=1e-12)


def test_params_roundtrip_toml_and_vector(tmp_path):
    p = VesselParams(m11=13.5, d33=1.1)
    path = p.save(tmp_path / "p.toml", comment="identified")
    assert VesselParams.load(path) == p
    assert VesselParams.from_vector(p.to_vector()) == p
    q = VesselParams.from_vector([20.0, 9.0], names=("m22", "d22"))
    assert (q.m22, q.d22, q.m11) == (20.0, 9.0, 12.0)


@pytest.mark.parametrize("text,needle", [
    ("[vessel]\nm11 = -1\n", "must be positive"),
    ("[vessel]\nmass = 3\n", "unknown key(s) mass"),
    ("m11 = 3\n", "no [vessel] table"),
    ("[vessel\n", "not valid TOML"),
])
def test_bad_parameter_files(tmp_path, text, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=None) as err:
        VesselParams.load(path)
    assert needle in str(err.value)


def test_frames_roundtrip_and_convention():
    # heading north in the internal frame = +y in ENU, yaw pi/2
    x, y, psi, u, v, r = enu_to_internal(1.0, 2.0, math.pi / 2, 0.3, 0.1, 0.2)
    assert (float(x), float(y), float(psi)) == (2.0, 1.0, 0.0)
    assert (float(v), float(r)) == (-0.1, -0.2)
    back = internal_to_enu(x, y, psi, u, v, r)
    np.testing.assert_allclose([float(b) for b in back], [1.0, 2.0, math.pi / 2, 0.3, 0.1, 0.2])
    assert float(wrap_angle(3 * math.pi)) == pytest.approx(-math.pi)
