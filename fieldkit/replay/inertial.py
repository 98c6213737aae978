"""The disturbance from odometry *and* IMU: velocities fused with the measured accelerations.

Differentiating logged velocities amplifies their noise: odometry with 1 cm/s
of white noise forces a long smoothing window on ν̇, and the window's bias
then dominates the reconstructed force. A boat's IMU measures the body
accelerations directly (``ax = u̇ − r v``, ``ay = v̇ + r u`` at the origin of the
body frame, ``wz = r``), so the fused reconstruction takes the fast part of ν
from the IMU and uses the odometry only for what the IMU cannot give: the
velocities' slow part, and with it the IMU's offsets.

**Method.** ``g = ν̇ − M⁻¹B f`` is the measured acceleration minus the part the
held thrust command explains: τ/M minus the model's damping and Coriolis
terms, continuous across the commands' steps.

1. IMU velocity ν_I: ∫ M⁻¹B f dt exactly (zero-order hold) plus the trapezoid
   integral of ``g`` over the IMU's own samples;
2. complementary filter ν̂ = ν_I + LP(ν_odom − ν_I), LP a zero-phase
   second-order Butterworth low-pass (:mod:`fieldkit.replay.filters`: scipy's ``butter``, ``filtfilt``)
   around the difference's least-squares line, so the odometry sets the slow
   part and the IMU the fast one. The crossover follows the two noise levels,
   ω_c = n_a / n_v (white-noise densities of the IMU acceleration and of the
   odometry velocity, each estimated from the data; the bandwidth of the
   steady Kalman filter of a random walk), within :data:`CROSSOVER_HZ`. The
   yaw rate: the gyro with its offset taken from the odometry, then the
   inverse-variance mean of gyro and odometry;
3. h = ν̂ − ∫M⁻¹B f is differentiated (Savitzky–Golay, ``savgol_filter``,
   quadratic); over three samples that is the central difference, i.e. the
   exact mean of ḣ over the two control periods around a sample — the
   footing of the simulator's truth, which is a mean over each period. The
   window grows from there only while the noise it lets through (known from
   the noise estimate: a random walk for the integrated IMU, white for the
   gyro) exceeds :data:`NOISE_SHARE` of the force;
4. τ̂ = M ḣ + C(ν̂)ν̂ + D ν̂ (the last two as two-period means). The thrust
   cancels, so the command's timing does not leak into τ̂; the current stays
   lumped in, as in :mod:`fieldkit.replay.reconstruct`.

**Assumptions.**

* *Bias*: a constant accelerometer offset (a tilted mount leaks g·sin(tilt)
  into ``ax, ay``) makes ν_I drift along a line, which the low-pass keeps
  exactly: the offset is removed and reported (``imu_bias``), and noted above
  :data:`BIAS_FLAG_MPS2`. A gyro offset is removed the same way. Biases that
  wander are removed down to the crossover, not faster.
* *Lever arm*: the IMU sits at the body frame's origin, or its offset is given
  (``lever_arm_m``, forward and starboard): then ``ax + ṙ l_y + r² l_x`` and
  ``ay − ṙ l_x + r² l_y`` are the accelerations at the origin.
* *Rates and clocks*: IMU and odometry share the log's clock; the IMU may run
  at any rate (its samples are used where they are; a point-sampled IMU
  slower than the disturbance's roughness aliases it, an averaging one does
  not), but must cover the run without holes longer than :data:`MAX_GAP_S`.
  A sample stamped at a command instant feels the new command, as a
  simulated IMU does.
* *Consistency*: an IMU whose velocities disagree with the odometry beyond
  its noise (a wrong frame, sign or unit) is not used; the reconstruction
  falls back to the odometry alone and says why.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from fieldkit.model.params import VesselParams
from fieldkit.recording.recording import Recording

__all__ = ["InertialFusion", "fuse_imu", "imu_samples", "noise_std", "coriolis_force", "thrust_force",
           "CROSSOVER_HZ", "MAX_GAP_S", "BIAS_FLAG_MPS2", "AGREEMENT_FACTOR", "WINDOWS_S", "NOISE_SHARE"]

#: Range of the complementary filter's crossover frequency [Hz]; at or above the odometry's Nyquist
#: frequency the filter passes the odometry unchanged (odometry quieter than the IMU).
CROSSOVER_HZ: tuple[float, float] = (0.05, math.inf)
#: Longest hole in the IMU samples the fusion bridges [s].
MAX_GAP_S = 0.5
#: Estimated accelerometer bias above which the reconstruction notes it [m/s²].
BIAS_FLAG_MPS2 = 0.05
#: The fused velocity may differ from the odometry by this many times the odometry's noise (plus 5 mm/s).
AGREEMENT_FACTOR = 3.0
#: Candidate windows of the differentiator [s], shortest first (0.2 s at 10 Hz: the central difference).
WINDOWS_S: tuple[float, ...] = (0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0, 3.0)
#: Largest share of the reconstructed force the differentiator may let through as noise.
NOISE_SHARE = 0.10


@dataclass(frozen=True)
class InertialFusion:
    """The result of :func:`fuse_imu`: body-frame τ̂ on the table's times, and what the fusion found.

    Attributes:
        tau_body: ``(n, 3)`` reconstructed disturbance ``X, Y`` [N], ``N`` [N m], body frame.
        nu: ``(n, 3)`` fused velocities ``u, v`` [m/s], ``r`` [rad/s].
        crossover_hz: Crossover of the surge/sway complementary filter [Hz].
        windows_s: Windows of the differentiator (surge/sway, yaw) [s].
        imu_rate_hz: Median rate of the IMU samples used [Hz].
        bias: Estimated IMU biases ``ax, ay`` [m/s²] and ``wz`` [rad/s].
        notes: What a user should know (a large bias, ...).
    """

    tau_body: np.ndarray
    nu: np.ndarray
    crossover_hz: float
    windows_s: tuple[float, float]
    imu_rate_hz: float
    bias: dict[str, float]
    notes: tuple[str, ...] = field(default_factory=tuple)


def coriolis_force(nu: np.ndarray, p: VesselParams) -> np.ndarray:
    """C(ν)ν of DESIGN §3 for rows of ``nu`` ``(n, 3)``."""
    u, v, r = nu[:, 0], nu[:, 1], nu[:, 2]
    return np.stack([-p.m22 * v * r, p.m11 * u * r, (p.m22 - p.m11) * u * v], axis=1)


def thrust_force(f: np.ndarray, p: VesselParams) -> np.ndarray:
    """B f of DESIGN §3 for rows of delivered thrusts ``f`` ``(n, 4)``."""
    a, b = p.a_d / 2, p.b_d / 2
    return np.stack([f[:, 0] + f[:, 1], f[:, 2] + f[:, 3], a * (f[:, 0] - f[:, 1]) + b * (f[:, 2] - f[:, 3])], axis=1)


def noise_std(values: np.ndarray) -> np.ndarray:
    """White-noise std of each column of ``values`` (smooth signal + noise), estimated from the data.

    The residual of a 5-sample quadratic fit is nearly pure noise for signals
    as smooth as a boat's motion; its median absolute deviation, corrected for
    the fit's own share of the noise, estimates the noise std robustly.
    """
    from fieldkit.replay.filters import savgol_coeffs, savgol_filter

    x = np.asarray(values, float)
    if len(x) < 5:
        return np.zeros(x.shape[1:])
    e = x - savgol_filter(x, 5, 2, axis=0)
    h = savgol_coeffs(5, 2)[2]
    return np.median(np.abs(e - np.median(e, axis=0)), axis=0) / 0.6745 / math.sqrt(1.0 - h)


def imu_samples(rec: Recording, t_first: float, t_last: float) -> tuple[pd.DataFrame | None, str]:
    """The finite IMU rows (``wz, ax, ay``) covering ``[t_first, t_last]``, or None and the reason why not."""
    if not rec.has("imu"):
        return None, "no IMU in the recording"
    imu = rec.table("imu")
    if not {"wz", "ax", "ay"} <= set(imu.columns):
        return None, "the IMU table lacks wz, ax or ay"
    imu = imu[["wz", "ax", "ay"]].astype(float)
    imu = imu[np.isfinite(imu.to_numpy()).all(axis=1)]
    t = imu.index.to_numpy(float)
    keep = (t >= t_first - MAX_GAP_S) & (t <= t_last + MAX_GAP_S)
    imu, t = imu[keep], t[keep]
    if len(t) > 1:
        last = np.r_[np.diff(t) > 0, True]  # of equal stamps keep the last
        imu, t = imu[last], t[last]
    if len(t) < 10:
        return None, f"only {len(t)} finite IMU samples during the run"
    gaps = np.diff(np.r_[t_first, t, t_last])
    if gaps.max() > MAX_GAP_S + 1e-9:
        return None, f"the IMU has a hole of {gaps.max():.2f} s (the fusion bridges at most {MAX_GAP_S} s)"
    return imu, ""


def _lowpass(x: np.ndarray, t: np.ndarray, cutoff_hz: float) -> np.ndarray:
    """Zero-phase 2nd-order Butterworth low-pass of the columns of ``x`` that keeps their least-squares line."""
    from fieldkit.replay.filters import butter_lowpass2, filtfilt_gust

    A = np.stack([np.ones_like(t), t - t[0]], axis=1)
    coef, *_ = np.linalg.lstsq(A, x, rcond=None)
    line = A @ coef
    dt = float(np.median(np.diff(t)))
    wn = 2.0 * cutoff_hz * dt
    if wn >= 0.99:
        return x.copy()
    b, a = butter_lowpass2(wn)
    return line + filtfilt_gust(b, a, x - line)


def _crossover(sigma_v: float, rate_v: float, sigma_a: float, rate_a: float) -> float:
    """ω_c / 2π from the noise densities n_a (acceleration) and n_v (velocity), clipped to CROSSOVER_HZ."""
    n_v = sigma_v * math.sqrt(2.0 / rate_v)
    n_a = sigma_a * math.sqrt(2.0 / rate_a)
    fc = n_a / max(n_v, 1e-12) / (2.0 * math.pi)
    return float(min(max(fc, CROSSOVER_HZ[0]), CROSSOVER_HZ[1]))


def _integral(t_imu: np.ndarray, g: np.ndarray, t: np.ndarray) -> np.ndarray:
    """∫ g dt from ``t[0]`` to each ``t`` (trapezoid over the IMU samples and the grid points)."""
    from fieldkit.replay.filters import cumulative_trapezoid

    times = np.union1d(t, t_imu[(t_imu > t[0]) & (t_imu < t[-1])])
    vals = np.stack([np.interp(times, t_imu, g[:, j]) for j in range(g.shape[1])], axis=1)
    G = cumulative_trapezoid(vals, times)
    return G[np.searchsorted(times, t)]


def _samples(window_s: float, dt: float, n: int) -> int:
    w = max(int(round(window_s / dt)) | 1, 3)
    return min(w, n if n % 2 else n - 1)


def _derivative(h: np.ndarray, dt: float, window_s: float) -> np.ndarray:
    """Savitzky–Golay derivative (quadratic; over three samples the central difference, i.e. the exact mean
    of the derivative over the two periods around each sample)."""
    from fieldkit.replay.filters import savgol_filter

    return savgol_filter(h, _samples(window_s, dt, len(h)), 2, deriv=1, delta=dt, axis=0, mode="interp")


def _choose(h: np.ndarray, dt: float, scale: np.ndarray, force_rms: float, walk: bool) -> float:
    """The shortest of :data:`WINDOWS_S` whose noise on ``scale · ḣ`` stays within :data:`NOISE_SHARE` of the force.

    ``walk``: the noise of ``h`` is a random walk (integrated IMU noise), whose
    per-sample steps are white; else ``h`` carries white noise (a measured rate).
    """
    from fieldkit.replay.filters import savgol_coeffs

    sigma = float(np.linalg.norm(noise_std(np.diff(h, axis=0) if walk else h) * scale))
    for window in WINDOWS_S:
        w = _samples(window, dt, len(h))
        c = savgol_coeffs(w, 2, deriv=1, delta=dt)
        gain = np.cumsum(c[::-1])[:-1] if walk else c  # a walk's step i enters every later sample
        noise = sigma * float(np.linalg.norm(gain))
        if noise <= NOISE_SHARE * max(force_rms, 1e-9) or w >= len(h) - 2:
            return window
    return WINDOWS_S[-1]


def _period_mean(x: np.ndarray) -> np.ndarray:
    """Trapezoid mean over ``[t_{k-1}, t_{k+1}]`` of samples on a uniform grid (the truth's footing)."""
    out = x.copy()
    out[1:-1] = 0.25 * x[:-2] + 0.5 * x[1:-1] + 0.25 * x[2:]
    return out


def _fused_yaw_rate(t: np.ndarray, ti: np.ndarray, wz: np.ndarray,
                    nu_odom: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The yaw rate on the table's times: the gyro without its offset (kept from the odometry below the lowest
    crossover), then the inverse-variance mean of gyro and odometry.

    Returns ``r̂``, the offset-free gyro, the gyro on the table's times and the odometry's yaw-rate noise.
    """
    wz_t = np.interp(t, ti, wz)
    sigma_r = float(noise_std(nu_odom[:, 2:3])[0])
    sigma_g = float(noise_std(wz[:, None])[0])
    r_gyro = wz_t + _lowpass(nu_odom[:, 2:3] - wz_t[:, None], t, CROSSOVER_HZ[0])[:, 0]
    weight = sigma_r**2 / max(sigma_r**2 + sigma_g**2, 1e-30)
    return weight * r_gyro + (1.0 - weight) * nu_odom[:, 2], r_gyro, wz_t, sigma_r


def _fused_surge_sway(t: np.ndarray, ti: np.ndarray, acc: np.ndarray, a_f: np.ndarray, thrust_int: np.ndarray,
                      nu_odom: np.ndarray, r_hat: np.ndarray, sigma_v: np.ndarray, crossover_hz: float | None,
                      rate_imu: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Surge and sway: the integrated accelerometer above the crossover, the odometry below it.

    Returns the fused ``u, v``, the accelerometer's own ``u, v`` and the crossover [Hz].
    """
    dt = float(np.median(np.diff(t)))
    nu_xy = nu_odom
    fc = CROSSOVER_HZ[0] if crossover_hz is None else float(crossover_hz)
    for _ in range(2):  # the kinematic terms r v, r u with the odometry first, then with the fused velocities
        u_i, v_i, r_i = (np.interp(ti, t, c) for c in (nu_xy[:, 0], nu_xy[:, 1], r_hat))
        g = np.stack([acc[:, 0] + r_i * v_i, acc[:, 1] - r_i * u_i], axis=1) - a_f
        nu_imu = thrust_int + _integral(ti, g, t)
        if crossover_hz is None:
            sigma_a = noise_std(g)
            fc = max(_crossover(float(sv), 1.0 / dt, float(sa), rate_imu) for sv, sa in zip(sigma_v, sigma_a))
        nu_xy = nu_imu + _lowpass(nu_odom - nu_imu, t, fc)
    return nu_xy, nu_imu, fc


def _disagreement(nu_odom: np.ndarray, nu_hat: np.ndarray, sigma: np.ndarray) -> str | None:
    """Why the IMU is not used (the fusion strays from the odometry by more than its noise allows), or None."""
    misfit = np.sqrt(np.mean((nu_odom - nu_hat) ** 2, axis=0))
    allowed = AGREEMENT_FACTOR * sigma + 0.005
    if np.any(misfit > allowed):
        axis = ["surge", "sway", "yaw"][int(np.argmax(misfit / allowed))]
        noise = float(sigma.max())
        return (f"the IMU disagrees with the odometry in {axis} (RMS difference {misfit.max():.3g} against a "
                f"noise of {noise:.3g}): check its frame, signs, units and clock, or its bias wanders faster "
                "than the fusion follows")
    return None


def _fusion_windows(h: np.ndarray, t: np.ndarray, dt: float, M: np.ndarray,
                    rest: np.ndarray) -> tuple[float, float]:
    """Differentiator windows (surge/sway, yaw) [s] chosen from the noise share of the force's size."""
    rough = M * np.gradient(h, t, axis=0) + rest  # the force's size, for the noise share
    force_xy = float(np.sqrt(np.mean(np.sum(rough[:, :2] ** 2, axis=1))))
    return (_choose(h[:, :2], dt, M[:2], force_xy, walk=True),
            _choose(h[:, 2:], dt, M[2:], float(np.sqrt(np.mean(rough[:, 2] ** 2))), walk=False))


def fuse_imu(table: pd.DataFrame, imu: pd.DataFrame, params: VesselParams,
             thrust_gains: Sequence[float] = (1.0, 1.0, 1.0, 1.0), *,
             windows_s: tuple[float, float] | None = None, crossover_hz: float | None = None,
             lever_arm_m: tuple[float, float] = (0.0, 0.0)) -> InertialFusion | str:
    """τ̂ in the body frame from the logged table (state + thrust) and the IMU; see the module docstring.

    Args:
        table: The :func:`~fieldkit.replay.reconstruct.logged_table` (uniform times, ``u v r psi f1..f4``).
        imu: IMU rows ``wz, ax, ay`` covering the table (:func:`imu_samples`).
        params: Model parameters.
        thrust_gains: Delivered/commanded gains of f1..f4.
        windows_s: Differentiator windows (surge/sway, yaw) [s]; None chooses them from the noise.
        crossover_hz: Crossover of the surge/sway filter [Hz]; None chooses it from the noise.
        lever_arm_m: IMU position in the body frame (forward, starboard) [m].

    Returns:
        The fusion, or a string saying why the IMU was not used (it disagrees with the odometry).
    """
    t = table.index.to_numpy(float)
    dt = float(np.median(np.diff(t)))
    nu_odom = table[["u", "v", "r"]].to_numpy(float)
    f = table[["f1", "f2", "f3", "f4"]].to_numpy(float) * np.asarray(thrust_gains, float)
    M = np.array([params.m11, params.m22, params.m33])
    D = np.array([params.d11, params.d22, params.d33])
    a_f = thrust_force(f, params) / M  # acceleration of the held command, row k over [t_k, t_k+1)
    thrust_int = np.vstack([np.zeros((1, 3)), np.cumsum(a_f[:-1] * np.diff(t)[:, None], axis=0)])

    ti = imu.index.to_numpy(float)
    rate_imu = float(1.0 / np.median(np.diff(ti)))
    k = np.clip(np.searchsorted(t, ti + 1e-6, side="right") - 1, 0, len(t) - 1)  # the command in force at ti
    wz = imu["wz"].to_numpy(float)
    acc = imu[["ax", "ay"]].to_numpy(float)
    r_hat, r_gyro, wz_t, sigma_r = _fused_yaw_rate(t, ti, wz, nu_odom)
    if lever_arm_m[0] or lever_arm_m[1]:
        r_i = np.interp(ti, t, r_hat)
        rdot_i = np.interp(ti, t, np.gradient(r_hat, t))
        lx, ly = lever_arm_m
        acc = acc + np.stack([rdot_i * ly + r_i**2 * lx, -rdot_i * lx + r_i**2 * ly], axis=1)

    sigma_v = noise_std(nu_odom[:, :2])
    nu_xy, nu_imu, fc = _fused_surge_sway(t, ti, acc, a_f[k, :2], thrust_int[:, :2], nu_odom[:, :2], r_hat,
                                          sigma_v, crossover_hz, rate_imu)
    nu_hat = np.column_stack([nu_xy, r_hat])
    disagreement = _disagreement(nu_odom, nu_hat, np.r_[sigma_v, sigma_r])
    if disagreement is not None:
        return disagreement

    # h = ν̂ − ∫M⁻¹Bf: its derivative is τ/M minus the model's other terms, continuous across command steps
    h = nu_hat - thrust_int
    rest = _period_mean(coriolis_force(nu_hat, params) + D * nu_hat)
    if windows_s is None:
        windows_s = _fusion_windows(h, t, dt, M, rest)
    h_dot = np.column_stack([_derivative(h[:, :2], dt, windows_s[0]), _derivative(h[:, 2], dt, windows_s[1])])
    tau = M * h_dot + rest

    span = max(t[-1] - t[0], dt)
    A = np.stack([np.ones_like(t), t - t[0]], axis=1)
    slope = np.linalg.lstsq(A, nu_odom[:, :2] - nu_imu, rcond=None)[0][1]
    bias = {"ax": float(-slope[0]), "ay": float(-slope[1]), "wz": float(-np.mean(r_gyro - wz_t))}
    notes = []
    if max(abs(bias["ax"]), abs(bias["ay"])) > BIAS_FLAG_MPS2:
        notes.append(f"the accelerometer reads an offset of ({bias['ax']:.3f}, {bias['ay']:.3f}) m/s² over "
                     f"{span:.0f} s (a tilted mount?); it was estimated from the odometry and removed")
    return InertialFusion(tau, nu_hat, fc, (float(windows_s[0]), float(windows_s[1])), rate_imu, bias, tuple(notes))
