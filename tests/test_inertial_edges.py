"""The IMU fusion's edges (``replay.inertial``): the cases the survivors of its mutation run called for.

Each answer is computed here from the definition (a least-squares quadratic for the noise, the Butterworth
magnitude for the low-pass, the random walk's gains written out for the differentiator's noise), not by the
code under test. The boat: m = (12, 24, 1.5), d = (6, 8, 1.35), a_d = 0.45, b_d = 0.9 (DESIGN §3).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from fieldkit.model.params import VesselParams
from fieldkit.recording.recording import Recording
from fieldkit.replay import inertial as ins

M = np.array([12.0, 24.0, 1.5])
D = np.array([6.0, 8.0, 1.35])
A_D, B_D = 0.45, 0.90
P = VesselParams()


def _mad_noise(x: np.ndarray) -> np.ndarray:
    """The estimator written out: residual of a least-squares quadratic over 5 samples, MAD, fit share 17/35."""
    t = np.arange(5.0)
    e = np.column_stack([x[:, j] - np.polyval(np.polyfit(t, x[:, j], 2), t) for j in range(x.shape[1])])
    return np.median(np.abs(e - np.median(e, axis=0)), axis=0) / 0.6745 / math.sqrt(1.0 - 17.0 / 35.0)


def test_five_samples_are_enough_for_a_noise_estimate_and_each_column_has_its_own():
    x = np.array([[0.0, 1.0], [0.0, 0.0], [1.0, 0.0], [0.0, 3.0], [0.0, 0.0]])
    expected = _mad_noise(x)
    assert expected[0] != pytest.approx(expected[1]) and min(expected) > 0.05
    assert ins.noise_std(x) == pytest.approx(expected, rel=1e-9)


def _imu(t: np.ndarray) -> Recording:
    ones = np.ones(t.size)
    return Recording({"imu": pd.DataFrame({"wz": ones, "ax": ones, "ay": ones}, index=pd.Index(t, name="t_s"))})


def test_ten_imu_samples_suffice_and_equal_stamps_count_once():
    ten = np.round(np.arange(10) * 0.1, 9)
    imu, note = ins.imu_samples(_imu(ten), 0.0, 0.9)
    assert note == "" and len(imu) == 10
    assert ins.imu_samples(_imu(np.array([0.3, 0.3])), 0.0, 0.6) == (None, "only 1 finite IMU samples during the run")


def _amplitude(y: np.ndarray, t: np.ndarray, f: float) -> float:
    A = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)])
    c = np.linalg.lstsq(A, y, rcond=None)[0]
    return float(np.hypot(*c))


def test_the_low_pass_halves_a_sine_at_its_cutoff_and_falls_off_as_a_second_order_filter():
    dt, fc = 0.1, 0.1
    t = np.arange(0, 1200, dt)
    mid = slice(2000, -2000)  # far from the ends

    def gain(f: float) -> float:  # zero-phase (forward and back): |H|² of the prewarped 2nd-order Butterworth
        return 1.0 / (1.0 + (math.tan(math.pi * f * dt) / math.tan(math.pi * fc * dt)) ** 4)

    for f in (fc, 2 * fc):
        x = np.sin(2 * np.pi * f * t)[:, None]
        out = ins._lowpass(x, t, fc)[mid, 0]
        assert _amplitude(out, t[mid], f) == pytest.approx(gain(f), rel=0.01)
    assert gain(fc) == pytest.approx(0.5) and gain(2 * fc) < 0.06


def test_the_integral_starts_at_the_first_grid_time_and_uses_every_imu_sample_between():
    t = np.array([0.0, 1.0, 2.0])
    ti = np.round(np.arange(-0.5, 2.5001, 0.01), 9)  # the IMU covers half a second either side
    G = ins._integral(ti, np.column_stack([np.ones(ti.size), ti**2]), t)
    assert G[:, 0] == pytest.approx([0.0, 1.0, 2.0], abs=1e-9)
    assert G[:, 1] == pytest.approx(t**3 / 3, abs=1e-4)  # trapezoid of t² on 0.01 s steps: error 1.7e-5 per s


def _walk_gain(w: int, dt: float) -> float:
    """Noise gain of the derivative estimate on a random walk: step m enters the samples at and after it."""
    from scipy.signal import savgol_coeffs

    c = savgol_coeffs(w, 2, deriv=1, delta=dt, use="dot")  # weight of sample j of the window
    return math.sqrt(sum(sum(c[m:]) ** 2 for m in range(1, w)))


def test_the_window_for_a_random_walk_counts_each_step_in_every_later_sample():
    rng = np.random.default_rng(11)
    dt = 0.1
    h = np.cumsum(rng.normal(0, 0.003, (600, 2)), axis=0)
    scale = M[:2]
    sigma = float(np.linalg.norm(ins.noise_std(np.diff(h, axis=0)) * scale))
    noise = [sigma * _walk_gain(ins._samples(w, dt, len(h)), dt) for w in ins.WINDOWS_S]
    assert noise == sorted(noise, reverse=True)  # longer windows let less through
    samples = [ins._samples(w, dt, len(h)) for w in ins.WINDOWS_S]  # 0.2 s and 0.3 s are both 3 samples
    for k, window in enumerate(ins.WINDOWS_S):
        if k and samples[k] == samples[k - 1]:
            continue
        force = noise[k] / ins.NOISE_SHARE * 1.001  # just enough for this window, not for the one before
        assert ins._choose(h, dt, scale, force, walk=True) == window
    # the same h read as white noise (a measured rate) needs another window: the walk's gains matter
    assert ins._choose(h, dt, scale, noise[2] / ins.NOISE_SHARE * 1.001, walk=False) != ins.WINDOWS_S[2]


def test_a_run_of_eight_samples_takes_the_longest_window_that_leaves_two_out():
    rng = np.random.default_rng(4)
    h = rng.normal(0, 1.0, (8, 1))
    assert ins._choose(h, 0.1, np.array([1.0]), 0.0, walk=False) == 0.7  # 7 samples of 8 (5 of 8 leaves three)


def test_the_disagreement_names_the_axis_furthest_beyond_its_allowance():
    nu = np.zeros((10, 3))
    # surge: 0.03 of an allowed 3·0.01 + 0.005 = 0.035 (within); sway 0.01 of 0.005 (twice its allowance)
    why = ins._disagreement(nu, nu + [0.03, 0.01, 0.0], np.array([0.01, 0.0, 0.0]))
    assert why.startswith("the IMU disagrees with the odometry in sway (RMS difference 0.03 against a noise of 0.01)")


def test_the_fusion_windows_follow_the_size_of_the_force_per_axis():
    rng = np.random.default_rng(8)
    dt = 0.1
    t = np.round(np.arange(600) * dt, 9)
    h = np.column_stack([0.02 * t[:, None] + np.cumsum(rng.normal(0, 0.001, (600, 2)), axis=0),
                         0.01 * t + rng.normal(0, 0.005, 600)])
    rest = np.column_stack([np.full(600, 0.5), np.full(600, 0.5), np.full(600, 0.05)])
    rough = M * np.gradient(h, t, axis=0) + rest  # the force the noise is compared with, written out
    force_xy = float(np.sqrt(np.mean(rough[:, 0] ** 2 + rough[:, 1] ** 2)))
    force_n = float(np.sqrt(np.mean(rough[:, 2] ** 2)))
    expected = (ins._choose(h[:, :2], dt, M[:2], force_xy, walk=True),
                ins._choose(h[:, 2:], dt, M[2:], force_n, walk=False))
    assert ins._fusion_windows(h, t, dt, M, rest) == expected
    # the choice is sensitive here: half or twice either force, or the other noise model, picks another window
    assert ins._choose(h[:, :2], dt, M[:2], force_xy / 2, walk=True) != expected[0]
    assert ins._choose(h[:, :2], dt, M[:2], force_xy * 2, walk=True) != expected[0]
    assert ins._choose(h[:, :2], dt, M[:2], force_xy, walk=False) != expected[0]
    assert ins._choose(h[:, 2:], dt, M[2:], force_n / 2, walk=False) != expected[1]
    assert ins._choose(h[:, 2:], dt, M[2:], force_n * 2, walk=False) != expected[1]
    assert ins._choose(h[:, 2:], dt, M[2:], force_n, walk=True) != expected[1]
