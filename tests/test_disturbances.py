"""Disturbance statistics (DESIGN §5) and their scaling."""

import math

import numpy as np
import pytest

from fieldkit.errors import ConfigError
from fieldkit.sim.disturbances import CurrentSettings, DisturbanceProcess, WaveSettings, WindSettings, wind_force


def wave_series(scale=1.0, seed=0, seconds=2000.0, dt=0.01):
    proc = DisturbanceProcess(WaveSettings(), None, None, scale=scale, seed=seed)
    n = int(seconds / dt)
    out = np.empty(n)
    for k in range(n):
        _, tau = proc.step(dt, 0.0, 0.0, 0.0)
        out[k] = tau[1]  # beam-on waves at psi = 0 push along +y
    return out


def test_wave_force_reaches_about_one_newton():
    w = WaveSettings()
    y = wave_series()[5000:]
    predicted_std = w.gain * w.sigma / math.sqrt(4 * w.damping * w.omega0)
    assert np.std(y) == pytest.approx(predicted_std, rel=0.15)
    peaks = [np.max(np.abs(y[k:k + 10000])) for k in range(0, len(y) - 10000, 10000)]  # 100 s windows
    assert 0.7 < np.median(peaks) < 1.5


def test_wave_statistics_do_not_depend_on_step():
    coarse = wave_series(dt=0.02, seconds=2000.0)[2500:]
    fine = wave_series(dt=0.005, seconds=1000.0, seed=1)[10000:]
    assert np.std(coarse) == pytest.approx(np.std(fine), rel=0.2)


def test_wave_force_is_linear_in_scale():
    a = wave_series(scale=1.0, seed=4, seconds=50.0)
    b = wave_series(scale=2.5, seed=4, seconds=50.0)
    np.testing.assert_allclose(b, 2.5 * a, rtol=1e-9, atol=1e-12)


def test_current_stays_in_bounds_and_reverts_to_mean():
    proc = DisturbanceProcess(None, None, CurrentSettings(), scale=1.0, seed=2)
    speeds = []
    for _ in range(100000):
        nu_c, _ = proc.step(0.01, 0.0, 0.0, 0.0)
        speeds.append(math.hypot(nu_c[0], nu_c[1]))
    speeds = np.asarray(speeds)
    assert speeds.min() >= 0.0 and speeds.max() <= 0.2 + 1e-12
    assert speeds.max() > 0.18  # reaches the bound
    assert np.mean(speeds) == pytest.approx(0.1, abs=0.01)


def test_current_direction_in_body_frame():
    # current towards +y (east); a boat heading east (psi = pi/2) sees it from astern, as surge
    proc = DisturbanceProcess(None, None, CurrentSettings(direction=math.pi / 2), seed=0)
    nu_c, _ = proc.step(0.01, math.pi / 2, 0.0, 0.0)
    assert nu_c[0] == pytest.approx(0.1) and abs(nu_c[1]) < 1e-12


def test_wind_force_matches_formula_at_known_angles():
    s = WindSettings()  # 2.05 m/s blowing towards +y
    q = 0.5 * s.rho_air * s.speed**2
    X, Y, N = wind_force(s, 0.0, 0.0, 0.0)  # beam wind from port on a boat heading north
    assert Y == pytest.approx(q * s.cdt * s.area_lateral, rel=1e-12)
    assert Y == pytest.approx(0.2085, abs=1e-3)
    assert abs(X) < 1e-12 and abs(N) < 1e-12
    X, Y, N = wind_force(s, math.pi / 2, 0.0, 0.0)  # wind from astern on a boat heading east
    assert X == pytest.approx(q * s.cdl_stern * s.area_frontal, rel=1e-12)
    assert abs(Y) < 1e-12
    X, _, _ = wind_force(s, -math.pi / 2, 0.0, 0.0)  # head wind
    assert X == pytest.approx(-q * s.cdl_bow * s.area_frontal, rel=1e-12)


def test_wind_quartering_gives_yaw_moment_sign():
    s = WindSettings()
    # wind towards +y on a boat heading north-west comes from its port bow (gamma = pi/4):
    # the bow is pushed to starboard (N > 0)
    _, Y, N = wind_force(s, -math.pi / 4, 0.0, 0.0)
    assert Y > 0 and N > 0
    # heading north-east the same wind comes from the port quarter: the stern is pushed to starboard
    _, Y, N = wind_force(s, math.pi / 4, 0.0, 0.0)
    assert Y > 0 and N < 0


def test_wind_force_is_linear_in_scale():
    a = DisturbanceProcess(None, WindSettings(), None, scale=1.0).step(0.01, 0.3, 0.2, 0.0)[1]
    b = DisturbanceProcess(None, WindSettings(), None, scale=2.0).step(0.01, 0.3, 0.2, 0.0)[1]
    np.testing.assert_allclose(b, 2 * np.asarray(a), rtol=1e-12)


@pytest.mark.parametrize("scale", [-1.0, float("nan")])
def test_bad_scale(scale):
    with pytest.raises(ConfigError, match="scale"):
        DisturbanceProcess(WaveSettings(), None, None, scale=scale)
