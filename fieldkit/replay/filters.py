"""The replay's signal filters: Savitzky–Golay smoothing and differentiation, and a zero-phase Butterworth
low-pass, computed as ``scipy.signal`` computes them, without importing it.

``import scipy.signal`` takes 0.5–0.9 s (it rewrites the docstrings of its
several hundred functions at import), and every process that replays a run —
both of the demo's — needs only four of them. These are the same algorithms:

- :func:`savgol_coeffs` and :func:`savgol_filter` (``mode="interp"``: the
  window's least-squares polynomial inside, a polynomial fitted to the first
  and last windows at the ends) along the first axis, for odd windows;
- :func:`butter_lowpass2`, the second-order digital Butterworth low-pass
  (``scipy.signal.butter(2, wn)``: the bilinear transform of the analogue
  prototype at the pre-warped cut-off, in closed form);
- :func:`lfilter` (direct form II transposed, initial conditions ``zi``), solved
  as the banded lower-triangular system it is, by LAPACK's ``dtbtrs``;
- :func:`filtfilt_gust`, forward-backward filtering with Gustafsson's initial
  conditions (``scipy.signal.filtfilt(..., method="gust")``), which make the
  forward-backward and backward-forward results agree.

``tests/test_filters.py`` checks each against ``scipy.signal`` on random signals
(to 1e-9 of the signal's scale, 1e-12 for the coefficients).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["savgol_coeffs", "savgol_filter", "butter_lowpass2", "lfilter", "filtfilt_gust", "cumulative_trapezoid"]


def savgol_coeffs(window_length: int, polyorder: int, deriv: int = 0, delta: float = 1.0) -> np.ndarray:
    """The convolution coefficients of the Savitzky–Golay filter (``scipy.signal.savgol_coeffs``, centred)."""
    _check_window(window_length, polyorder)
    if deriv > polyorder:
        return np.zeros(window_length)
    half = window_length // 2
    x = np.arange(half, -half - 1, -1, dtype=float)  # reversed: coefficients for a convolution
    vander = x ** np.arange(polyorder + 1).reshape(-1, 1)
    y = np.zeros(polyorder + 1)
    y[deriv] = math.factorial(deriv) / delta ** deriv
    coeffs, *_ = np.linalg.lstsq(vander, y, rcond=None)
    return coeffs


def savgol_filter(x: np.ndarray, window_length: int, polyorder: int, deriv: int = 0, delta: float = 1.0,
                  axis: int = 0, mode: str = "interp") -> np.ndarray:
    """``scipy.signal.savgol_filter(x, window_length, polyorder, deriv, delta, axis=0, mode="interp")``.

    Along the first axis only, and only ``mode="interp"`` (the arguments are there so a call reads as
    scipy's): inside, the least-squares polynomial of each window (its ``deriv``-th derivative); at each
    end, the polynomial fitted to the first (last) window, evaluated at the samples it covers.

    Raises:
        ValueError: a window longer than the data, an even window, or an order the window cannot hold.
    """
    if axis != 0 or mode != "interp":
        raise ValueError("this savgol_filter works along axis 0 in mode 'interp' only")
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    if window_length > n:
        raise ValueError(f"the window ({window_length} samples) is longer than the data ({n})")
    coeffs = savgol_coeffs(window_length, polyorder, deriv, delta)
    half = window_length // 2
    y = np.empty_like(x)
    windows = np.lib.stride_tricks.sliding_window_view(x, window_length, axis=0)  # (n - w + 1, ..., w)
    y[half:n - half] = windows @ coeffs[::-1]
    for start, first, last in ((0, 0, half), (n - window_length, n - half, n)):
        y[first:last] = _edge(x[start:start + window_length], first - start, last - start, polyorder, deriv, delta)
    return y


def _edge(block: np.ndarray, first: int, last: int, polyorder: int, deriv: int, delta: float) -> np.ndarray:
    """The ``deriv``-th derivative of the polynomial fitted to ``block`` at its samples ``first..last-1``."""
    flat = block.reshape(block.shape[0], -1)
    coeffs = np.polyfit(np.arange(block.shape[0]), flat, polyorder)  # highest power first, one column per signal
    for _ in range(deriv):
        coeffs = coeffs[:-1] * np.arange(len(coeffs) - 1, 0, -1).reshape(-1, 1)
    if len(coeffs) == 0:
        coeffs = np.zeros((1, flat.shape[1]))
    values = np.polyval(coeffs, np.arange(first, last).reshape(-1, 1)) / delta ** deriv
    return values.reshape((last - first, *block.shape[1:]))


def _check_window(window_length: int, polyorder: int) -> None:
    if window_length % 2 == 0 or window_length < 1:
        raise ValueError(f"the Savitzky-Golay window must be a positive odd number of samples, got {window_length}")
    if polyorder >= window_length:
        raise ValueError(f"polyorder {polyorder} must be less than the window ({window_length} samples)")


def butter_lowpass2(wn: float) -> tuple[np.ndarray, np.ndarray]:
    """``scipy.signal.butter(2, wn)``: the 2nd-order Butterworth low-pass, ``wn`` the cut-off as a fraction
    of the Nyquist frequency (0 < wn < 1). Returns ``(b, a)`` with ``a[0] = 1``."""
    if not 0.0 < wn < 1.0:
        raise ValueError(f"the cut-off must lie between 0 and 1 (of the Nyquist frequency), got {wn}")
    k = math.tan(math.pi * wn / 2.0)
    norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k * k)
    b0 = k * k * norm
    return (np.array([b0, 2.0 * b0, b0]),
            np.array([1.0, 2.0 * (k * k - 1.0) * norm, (1.0 - math.sqrt(2.0) * k + k * k) * norm]))


def lfilter(b: np.ndarray, a: np.ndarray, x: np.ndarray, zi: np.ndarray | None = None) -> np.ndarray:
    """``scipy.signal.lfilter(b, a, x, axis=0, zi=zi)[0]``: the IIR filter along the first axis.

    ``zi`` holds the direct-form-II-transposed state before the first sample, one row per delay (shape
    ``(order,)`` or ``(order, columns)``). The filter's difference equation over the whole signal is a
    banded lower-triangular system with the denominator on its diagonals; ``zi`` enters the first ``order``
    right-hand sides.
    """
    from scipy.linalg.lapack import dtbtrs

    b, a = np.asarray(b, float) / float(a[0]), np.asarray(a, float) / float(a[0])
    x = np.asarray(x, dtype=float)
    n, order = x.shape[0], max(len(a), len(b)) - 1
    b, a = np.pad(b, (0, order + 1 - len(b))), np.pad(a, (0, order + 1 - len(a)))
    rhs = b[0] * x
    for j in range(1, min(order, n - 1) + 1):
        rhs[j:] += b[j] * x[:-j]
    if zi is not None:
        zi = np.asarray(zi, dtype=float)
        rhs[:min(order, n)] += zi.reshape((order, *x.shape[1:]))[:min(order, n)]
    if order == 0 or n == 0:
        return rhs
    band = np.zeros((order + 1, n))
    band[:] = a.reshape(-1, 1)  # band[i, j] = A[j + i, j]: the diagonal, then the sub-diagonals
    flat = np.asfortranarray(rhs.reshape(n, -1))
    y, info = dtbtrs(band, flat, uplo="L")
    if info != 0:  # a0 = 1 on the diagonal: the system is never singular
        raise ValueError(f"LAPACK dtbtrs failed with info {info}")
    return y.reshape(x.shape)


def filtfilt_gust(b: np.ndarray, a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``scipy.signal.filtfilt(b, a, x, axis=0, method="gust")``: zero-phase filtering along the first axis
    with Gustafsson's initial conditions (F. Gustafsson, IEEE Trans. Signal Processing 44(4), 1996), the
    whole signal taken as the impulse response's length (scipy's ``irlen=None``)."""
    x = np.asarray(x, dtype=float)
    order = max(len(a), len(b)) - 1
    if order == 0:
        return (float(b[0]) / float(a[0])) ** 2 * x
    n = x.shape[0]
    obs = np.zeros((n, order))  # the response to each initial state: the observability matrix
    unit = np.zeros(order)
    unit[0] = 1.0
    obs[:, 0] = lfilter(b, a, np.zeros(n), zi=unit)
    for k in range(1, order):
        obs[k:, k] = obs[:-k, 0]
    s = lfilter(b, a, obs[::-1])
    m = np.hstack((s[::-1] - obs, obs[::-1] - s))
    flat = x.reshape(n, -1)
    y_fb = lfilter(b, a, lfilter(b, a, flat)[::-1])[::-1]
    y_bf = lfilter(b, a, lfilter(b, a, flat[::-1])[::-1])
    ic, *_ = np.linalg.lstsq(m, y_bf - y_fb, rcond=None)  # (2 order, columns)
    y = y_fb + np.hstack((s[::-1], obs[::-1])) @ ic
    return y.reshape(x.shape)


def cumulative_trapezoid(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``scipy.integrate.cumulative_trapezoid(y, x, axis=0, initial=0)``: the running trapezoid integral of
    the rows of ``y`` over the sample points ``x`` (the same arithmetic)."""
    y = np.asarray(y, dtype=float)
    d = np.diff(np.asarray(x, dtype=float)).reshape((-1,) + (1,) * (y.ndim - 1))
    out = np.zeros_like(y)
    out[1:] = np.cumsum(d * (y[1:] + y[:-1]) / 2.0, axis=0)
    return out
