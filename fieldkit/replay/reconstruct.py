"""The disturbance the boat met, reconstructed from its log (DESIGN §7).

From the logged velocities ν and commanded thrust f, with the (identified)
model: τ̂ = M ν̇ + C(ν)ν + D ν − B (g ∘ f), ``g`` the thrust gains.

**With an IMU** (an ``imu`` table with ``wz, ax, ay``) the measured
accelerations are fused with the odometry (:mod:`fieldkit.replay.inertial`):
ν̇ then needs no long smoothing window, and noisy odometry costs little.
Without one, or when it disagrees with the odometry, ν̇ and the
smoothed right-hand side come from a Savitzky–Golay filter (a local
polynomial fit, :mod:`fieldkit.replay.filters`: the derivative of noisy velocities without amplifying the
noise as finite differences do). The same filter smooths every term, so τ̂ is
the smoothed disturbance, not the disturbance plus the filter's lag against
the thrust. The thrust command ``f_k`` acts over ``[t_k, t_k + dt)``; at the
sample instant ``t_k`` the mean of the neighbouring commands is used.

The result is stored in the inertial frame (``X, Y`` towards x/north, y/east,
``N`` the yaw moment), so a counterfactual boat that heads elsewhere meets
the same water: :class:`~fieldkit.sim.loop.TableDisturbance` turns it back
into the body frame of the simulated heading.

**The current is lumped in.** The plant feels the current through the
current-relative velocity ν_r = ν − ν_c; the reconstruction sees only ν, so
τ̂ = τ_env + D ν_c + C(ν)ν − C(ν_r)ν_r: the force that, applied to a boat in
still water, has the same effect. For simulated recordings (a ``disturbance``
table with the true τ_env and the inertial current ``uc, vc``) the truth is
put on the same footing (:func:`equivalent_truth`) and the RMS error reported.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from fieldkit.errors import RecordingError
from fieldkit.model.frames import wrap_angle
from fieldkit.model.params import VesselParams
from fieldkit.recording.recording import Recording
from fieldkit.replay.inertial import coriolis_force, fuse_imu, imu_samples, noise_std, thrust_force

__all__ = ["logged_table", "reconstruct_disturbance", "choose_window", "velocity_noise", "equivalent_truth",
           "disturbance_rms_error", "WINDOWS_S", "NOISE_SHARE", "DEFAULT_POLYORDER"]

#: Candidate Savitzky–Golay windows [s] of the automatic choice, shortest (least smoothing bias) first.
WINDOWS_S: tuple[float, ...] = (0.5, 0.7, 1.0, 1.5, 2.0, 3.0, 4.0)
#: Largest share of the reconstructed force the differentiator may let through as velocity noise.
NOISE_SHARE = 0.15
DEFAULT_POLYORDER = 3
_F = ["f1", "f2", "f3", "f4"]
_NU = ["u", "v", "r"]


def logged_table(rec: Recording, rate_hz: float | None = None) -> pd.DataFrame:
    """State and thrust of ``rec`` on one uniform timebase, holes filled by interpolation.

    Raises:
        RecordingError: No thrust table, or fewer than ten usable samples.
    """
    if not rec.has("thrust"):
        raise RecordingError("the recording has no thrust table: the replay needs the commanded thrust "
                             "(map the thrust topic)")
    table = rec.aligned(rate_hz)
    cols = ["x", "y", "psi", "u", "v", "r", *_F]
    good = table[cols].notna().all(axis=1).to_numpy()
    if good.sum() < 10:
        raise RecordingError(f"only {int(good.sum())} samples have both state and thrust; the replay needs at "
                             "least 10")
    first, last = np.flatnonzero(good)[[0, -1]]
    table = table.iloc[first:last + 1].copy()
    if not table[cols].notna().all(axis=None):  # short holes inside the run: interpolate (heading unwrapped)
        psi = table["psi"].to_numpy(float).copy()
        ok = ~np.isnan(psi)
        psi[ok] = np.unwrap(psi[ok])
        table["psi"] = psi
        table[cols] = table[cols].interpolate(method="index", limit_direction="both")
        table["psi"] = wrap_angle(table["psi"].to_numpy(float))
    return table


def _to_inertial(body: np.ndarray, psi: np.ndarray) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    return np.stack([c * body[:, 0] - s * body[:, 1], s * body[:, 0] + c * body[:, 1], body[:, 2]], axis=1)


def _window(n: int, dt: float, window_s: float, polyorder: int, strict: bool = True) -> int:
    w = int(round(window_s / dt)) | 1  # odd
    w = max(w, polyorder + 2 if (polyorder + 2) % 2 else polyorder + 3)
    if w > n and not strict:
        return n if n % 2 else n - 1
    if w > n:
        raise RecordingError(f"the recording is too short ({n} samples) for a {window_s} s smoothing window")
    return w


def velocity_noise(table: pd.DataFrame) -> np.ndarray:
    """White-noise level [m/s, m/s, rad/s] of the logged u, v, r, estimated from the data (:func:`noise_std`)."""
    return noise_std(table[_NU].to_numpy(float))


def choose_window(table: pd.DataFrame, params: VesselParams | None = None,
                  polyorder: int = DEFAULT_POLYORDER) -> float:
    """The shortest window of :data:`WINDOWS_S` whose noise on M ν̇ stays within :data:`NOISE_SHARE`.

    The noise a Savitzky–Golay differentiator passes is σ·‖c‖ (``c`` its
    coefficients), known once the velocity noise σ is estimated
    (:func:`velocity_noise`); its smoothing bias grows with the window. Clean
    (simulated) velocities get the shortest window, SLAM-like odometry a
    longer one.
    """
    from fieldkit.replay.filters import savgol_coeffs

    p = params or VesselParams()
    t = table.index.to_numpy(float)
    dt = float(np.median(np.diff(t)))
    sigma = velocity_noise(table)
    M = np.array([p.m11, p.m22, p.m33])
    # only windows the run holds: a short run gets the longest window that fits, never one it is refused for
    fits = [w for w in WINDOWS_S if int(round(w / dt)) | 1 <= len(t)]
    if not fits:
        return (len(t) if len(t) % 2 else len(t) - 1) * dt
    for window in fits:
        w = _window(len(t), dt, window, polyorder)
        noise = M * sigma * float(np.linalg.norm(savgol_coeffs(w, polyorder, deriv=1, delta=dt)))
        tau = reconstruct_disturbance(Recording({}), p, window_s=window, polyorder=polyorder, table=table,
                                      use_imu=False)
        force = float(np.sqrt(np.mean(tau["X"] ** 2 + tau["Y"] ** 2)))
        if math.hypot(noise[0], noise[1]) <= NOISE_SHARE * max(force, 1e-9):
            return window
    return fits[-1]


def reconstruct_disturbance(rec: Recording, params: VesselParams | None = None,
                            thrust_gains: Sequence[float] = (1.0, 1.0, 1.0, 1.0), *,
                            window_s: float | tuple[float, float] | None = None,
                            polyorder: int = DEFAULT_POLYORDER, table: pd.DataFrame | None = None,
                            use_imu: bool = True, lever_arm_m: tuple[float, float] = (0.0, 0.0)) -> pd.DataFrame:
    """τ̂ in the inertial frame: a DataFrame indexed by ``t_s`` with ``X, Y`` [N] and ``N`` [N m].

    With a usable IMU the accelerations are fused with the odometry
    (:mod:`fieldkit.replay.inertial`); without one (or when it disagrees with
    the odometry) ν̇ comes from the Savitzky–Golay differentiator alone.
    ``attrs`` say which: ``method`` (``"imu+odometry"`` or ``"odometry"``),
    ``window_s``, ``imu_note`` (why the IMU was not used, or what it showed),
    and with the IMU ``crossover_hz`` and ``imu_bias``.

    When ``rec`` is simulated (its ``disturbance`` table has ``X, Y, N, uc, vc``)
    the columns ``X_true, Y_true, N_true`` hold the truth on the same footing
    (see :func:`equivalent_truth`).

    Args:
        rec: A recording with state and thrust (and, best, an IMU).
        params: Model parameters (default: the paper's).
        thrust_gains: Delivered/commanded gains of f1..f4.
        window_s: Differentiator window [s]; with the IMU one for all axes or a (surge/sway, yaw) pair, without
            it the Savitzky–Golay window (a pair: its first entry). None chooses from the data's noise.
        polyorder: Savitzky–Golay polynomial order of the odometry-only path.
        table: The :func:`logged_table` of ``rec`` when already computed.
        use_imu: Fuse the IMU when the recording has a usable one.
        lever_arm_m: IMU position in the body frame (forward, starboard) [m].
    """
    from fieldkit.replay.filters import savgol_filter

    p = params or VesselParams()
    tab = logged_table(rec) if table is None else table
    note = "IMU not used"
    if use_imu:
        imu, note = imu_samples(rec, float(tab.index[0]), float(tab.index[-1]))
        if imu is not None:
            pair = None if window_s is None else (window_s if isinstance(window_s, tuple) else (window_s, window_s))
            fused = fuse_imu(tab, imu, p, thrust_gains, windows_s=pair, lever_arm_m=lever_arm_m)
            if not isinstance(fused, str):
                return _framed(rec, p, tab, fused.tau_body, {
                    "method": "imu+odometry", "window_s": fused.windows_s, "crossover_hz": fused.crossover_hz,
                    "imu_rate_hz": fused.imu_rate_hz, "imu_bias": fused.bias, "imu_note": "; ".join(fused.notes)})
            note = fused
    if isinstance(window_s, tuple):
        window_s = window_s[0]
    if window_s is None:
        window_s = choose_window(tab, p, polyorder)
    if not (math.isfinite(window_s) and window_s > 0) or polyorder < 1:
        raise RecordingError(f"smoothing window must be > 0 s and polyorder >= 1, got {window_s}, {polyorder}")
    t = tab.index.to_numpy(float)
    dt = float(np.median(np.diff(t)))
    w = _window(len(t), dt, window_s, polyorder)
    nu = tab[_NU].to_numpy(float)
    f = tab[_F].to_numpy(float) * np.asarray(thrust_gains, float)
    f_at = 0.5 * (f + np.vstack([f[:1], f[:-1]]))  # f_k acts over [t_k, t_k + dt): the mean at t_k
    M = np.array([p.m11, p.m22, p.m33])
    D = np.array([p.d11, p.d22, p.d33])
    nu_dot = savgol_filter(nu, w, polyorder, deriv=1, delta=dt, axis=0, mode="interp")
    rest = savgol_filter(coriolis_force(nu, p) + D * nu - thrust_force(f_at, p), w, polyorder, axis=0, mode="interp")
    return _framed(rec, p, tab, M * nu_dot + rest, {"method": "odometry", "window_s": float(window_s),
                                                    "imu_note": note})


def _framed(rec: Recording, p: VesselParams, tab: pd.DataFrame, tau_body: np.ndarray,
            attrs: dict[str, object]) -> pd.DataFrame:
    """τ̂ turned to the inertial frame with the truth beside it (when known) and ``attrs`` attached."""
    psi = np.unwrap(tab["psi"].to_numpy(float))
    out = pd.DataFrame(_to_inertial(tau_body, psi), index=pd.Index(tab.index.to_numpy(float), name="t_s"),
                       columns=["X", "Y", "N"])
    out.attrs.update(attrs)
    truth = equivalent_truth(rec, p, tab)
    if truth is not None:
        out[["X_true", "Y_true", "N_true"]] = truth
    return out


def equivalent_truth(rec: Recording, params: VesselParams, table: pd.DataFrame) -> np.ndarray | None:
    """The true disturbance as the reconstruction sees it, inertial ``(n, 3)`` at ``table``'s times, or None.

    τ_eq = τ_env + D ν_c + C(ν)ν − C(ν − ν_c)(ν − ν_c), ν_c the current in the
    body frame: the still-water force with the same effect as waves, wind and
    current together. The truth rows are means over each control period
    (``[t_k, t_k + dt)``), so the value at ``t_k`` is the mean of two rows, as
    for the thrust.
    """
    if not rec.has("disturbance"):
        return None
    dist = rec.table("disturbance")
    if not {"X", "Y", "N", "uc", "vc"} <= set(dist.columns) or len(dist) < 2:
        return None
    t = table.index.to_numpy(float)
    raw = np.stack([np.interp(t, dist.index.to_numpy(float), dist[c].to_numpy(float))
                    for c in ("X", "Y", "N", "uc", "vc")], axis=1)
    if not np.all(np.isfinite(raw)):
        return None
    raw = 0.5 * (raw + np.vstack([raw[:1], raw[:-1]]))
    psi = np.unwrap(table["psi"].to_numpy(float))
    nu = table[_NU].to_numpy(float)
    c, s = np.cos(psi), np.sin(psi)
    nu_c = np.stack([c * raw[:, 3] + s * raw[:, 4], -s * raw[:, 3] + c * raw[:, 4], np.zeros(len(t))], axis=1)
    D = np.array([params.d11, params.d22, params.d33])
    body = raw[:, :3] + D * nu_c + coriolis_force(nu, params) - coriolis_force(nu - nu_c, params)
    return _to_inertial(body, psi)


def disturbance_rms_error(tau: pd.DataFrame) -> dict[str, float] | None:
    """RMS error of the reconstruction against the truth, absolute and relative to the truth's RMS.

    ``{"X_n", "Y_n", "N_nm", "force_rel", "X_rel", "Y_rel", "N_rel"}``; ``force_rel``
    is the RMS of the horizontal force error vector over the RMS of the true
    horizontal force. None without a truth.
    """
    if "X_true" not in tau.columns:
        return None
    est = tau[["X", "Y", "N"]].to_numpy(float)
    true = tau[["X_true", "Y_true", "N_true"]].to_numpy(float)
    err = est - true
    rms = np.sqrt(np.mean(err**2, axis=0))
    ref = np.sqrt(np.mean(true**2, axis=0))
    force = float(np.sqrt(np.mean(np.sum(err[:, :2] ** 2, axis=1))) /
                  max(np.sqrt(np.mean(np.sum(true[:, :2] ** 2, axis=1))), 1e-12))
    rel = rms / np.maximum(ref, 1e-12)
    return {"X_n": float(rms[0]), "Y_n": float(rms[1]), "N_nm": float(rms[2]), "force_rel": force,
            "X_rel": float(rel[0]), "Y_rel": float(rel[1]), "N_rel": float(rel[2])}
