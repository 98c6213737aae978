"""fieldkit.replay.filters against scipy.signal: the same numbers, so the replay need not import it.

Random signals (seeded) of random lengths, windows, orders, derivatives and
cut-offs; every function equals scipy's to rounding. A planted error (the edge
polynomial evaluated one sample off, the wrong pre-warping, Gustafsson's
initial conditions dropped) moves the results by orders of magnitude more than
these tolerances.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate as si
import scipy.signal as ss

from fieldkit.replay import filters as F


def _cases(rng, count):
    for _ in range(count):
        n = int(rng.integers(5, 300))
        w = min(2 * int(rng.integers(1, 31)) + 1, n if n % 2 else n - 1)
        p = int(rng.integers(0, min(w - 1, 4) + 1))
        yield n, w, p, int(rng.integers(0, 3)), float(rng.uniform(0.01, 2.0))


def test_savgol_coefficients_and_filter_equal_scipys():
    rng = np.random.default_rng(20)
    for n, w, p, deriv, delta in _cases(rng, 200):
        assert np.allclose(F.savgol_coeffs(w, p, deriv, delta), ss.savgol_coeffs(w, p, deriv, delta),
                           rtol=1e-12, atol=1e-12 * np.abs(ss.savgol_coeffs(w, p, deriv, delta)).max())
        x = rng.normal(size=(n, 3)) * 5.0 + np.linspace(0.0, 30.0, n)[:, None] ** 2
        want = ss.savgol_filter(x, w, p, deriv=deriv, delta=delta, axis=0, mode="interp")
        got = F.savgol_filter(x, w, p, deriv=deriv, delta=delta, axis=0, mode="interp")
        assert got.shape == want.shape
        assert np.abs(got - want).max() <= 1e-9 * max(1.0, np.abs(want).max())
        one = rng.normal(size=n)  # a 1-D signal, scipy's defaults
        assert np.allclose(F.savgol_filter(one, w, p), ss.savgol_filter(one, w, p), rtol=0, atol=1e-10)


def test_savgol_edges_are_the_end_windows_polynomials():
    """The first and last samples: the derivative of the cubic through the first window, not a shortened window."""
    t = np.arange(21) * 0.1
    x = 2.0 - t + 0.5 * t ** 3  # a cubic: the fit is exact everywhere, the ends included
    assert np.allclose(F.savgol_filter(x, 9, 3, deriv=1, delta=0.1), -1.0 + 1.5 * t ** 2, atol=1e-10)


def test_savgol_refuses_what_it_cannot_do():
    with pytest.raises(ValueError, match="longer than the data"):
        F.savgol_filter(np.zeros(5), 7, 2)
    with pytest.raises(ValueError, match="odd"):
        F.savgol_coeffs(6, 2)
    with pytest.raises(ValueError, match="polyorder"):
        F.savgol_coeffs(5, 5)
    with pytest.raises(ValueError, match="axis 0"):
        F.savgol_filter(np.zeros((3, 9)), 5, 2, axis=1)


def test_butterworth_lfilter_and_gustafsson_filtfilt_equal_scipys():
    rng = np.random.default_rng(21)
    for _ in range(120):
        wn = float(rng.uniform(0.002, 0.98))
        b, a = F.butter_lowpass2(wn)
        b_s, a_s = ss.butter(2, wn)
        assert np.allclose(b, b_s, rtol=1e-12, atol=0) and np.allclose(a, a_s, rtol=1e-12, atol=1e-15)
        n = int(rng.integers(8, 2500))
        x = rng.normal(size=(n, 3)).cumsum(axis=0)
        scale = np.abs(x).max()
        zi = rng.normal(size=2)
        assert np.abs(F.lfilter(b, a, x[:, 0], zi=zi) - ss.lfilter(b_s, a_s, x[:, 0], zi=zi)[0]).max() <= 1e-10 * scale
        assert np.abs(F.lfilter(b, a, x) - ss.lfilter(b_s, a_s, x, axis=0)).max() <= 1e-10 * scale
        want = ss.filtfilt(b_s, a_s, x, axis=0, method="gust")
        assert np.abs(F.filtfilt_gust(b, a, x) - want).max() <= 1e-9 * scale


def test_the_zero_phase_low_pass_keeps_a_slow_sine_and_removes_a_fast_one():
    t = np.arange(4000) * 0.01
    slow, fast = np.sin(2 * np.pi * 0.05 * t), 0.5 * np.sin(2 * np.pi * 20.0 * t)
    b, a = F.butter_lowpass2(2.0 * 1.0 * 0.01)  # 1 Hz cut-off at 100 Hz
    out = F.filtfilt_gust(b, a, slow + fast)
    assert np.abs(out - slow)[200:-200].max() < 2e-3  # no lag, no attenuation of the slow part
    with pytest.raises(ValueError, match="between 0 and 1"):
        F.butter_lowpass2(1.0)


def test_cumulative_trapezoid_is_scipys():
    rng = np.random.default_rng(22)
    x = np.sort(rng.uniform(0.0, 10.0, 500))
    y = rng.normal(size=(500, 3))
    assert np.array_equal(F.cumulative_trapezoid(y, x), si.cumulative_trapezoid(y, x, axis=0, initial=0))
