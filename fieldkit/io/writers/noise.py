"""SLAM-like odometry noise for written recordings.

A SLAM or visual-odometry pose drifts slowly (a random walk) and jitters
(white noise); its velocity estimate is noisy too. :class:`OdomNoise` holds
the levels, :func:`noisy_states` applies them to a state table with a seeded
generator, so the same recording and seed always give the same noise.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import pandas as pd

from fieldkit.config import SettingsCheck
from fieldkit.model.frames import wrap_angle
from fieldkit.recording.recording import Recording

__all__ = ["OdomNoise", "noisy_states", "pose_variance", "add_odometry_noise"]

_NOISE_STREAM = 0x6F646F6D  # "odom": keeps this stream independent of the disturbance seeds


@dataclass(frozen=True)
class OdomNoise:
    """Noise levels of the logged odometry (internal frame, per axis, 1σ).

    Attributes:
        position_std_m: White position jitter [m].
        position_walk_m: Position random-walk drift, std growth per √s [m/√s]
            (0.005 gives about 5 cm after 100 s).
        heading_std_rad: White heading jitter [rad].
        heading_walk_rad: Heading random-walk drift per √s [rad/√s].
        velocity_std_mps: White noise on the surge and sway velocities [m/s].
        yaw_rate_std_rads: White noise on the yaw rate [rad/s].
    """

    position_std_m: float = 0.02
    position_walk_m: float = 0.005
    heading_std_rad: float = 0.01
    heading_walk_rad: float = 0.002
    velocity_std_mps: float = 0.01
    yaw_rate_std_rads: float = 0.005

    def __post_init__(self) -> None:
        SettingsCheck(self, "odometry noise setting").non_negative(*(f.name for f in fields(self)))


def _walk(rng_normals: np.ndarray, dt: np.ndarray, sigma: float) -> np.ndarray:
    return np.cumsum(rng_normals * np.sqrt(dt) * sigma)


def noisy_states(state: pd.DataFrame, noise: OdomNoise, seed: int) -> pd.DataFrame:
    """A copy of ``state`` (columns x, y, psi, u, v, r) with SLAM-like noise added.

    The draws come from ``numpy.random.default_rng([seed, "odom"])`` in one
    block, so they depend only on the seed and the number of samples.
    """
    t = state.index.to_numpy(dtype=float)
    n = len(t)
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, _NOISE_STREAM])
    z = rng.standard_normal((n, 9))
    dt = np.diff(t, prepend=t[0]) if n else t
    dt = np.clip(dt, 0.0, None)
    out = state.copy()
    out["x"] = out["x"].to_numpy() + noise.position_std_m * z[:, 0] + _walk(z[:, 1], dt, noise.position_walk_m)
    out["y"] = out["y"].to_numpy() + noise.position_std_m * z[:, 2] + _walk(z[:, 3], dt, noise.position_walk_m)
    out["psi"] = wrap_angle(out["psi"].to_numpy() + noise.heading_std_rad * z[:, 4]
                            + _walk(z[:, 5], dt, noise.heading_walk_rad))
    out["u"] = out["u"].to_numpy() + noise.velocity_std_mps * z[:, 6]
    out["v"] = out["v"].to_numpy() + noise.velocity_std_mps * z[:, 7]
    out["r"] = out["r"].to_numpy() + noise.yaw_rate_std_rads * z[:, 8]
    return out


def pose_variance(t_s: np.ndarray, noise: OdomNoise) -> tuple[np.ndarray, np.ndarray]:
    """Honest position and heading variances of the noisy odometry at ``t_s``.

    White variance plus the random-walk variance accumulated since the start.
    """
    elapsed = np.clip(np.asarray(t_s, float) - (t_s[0] if len(t_s) else 0.0), 0.0, None)
    return (noise.position_std_m ** 2 + noise.position_walk_m ** 2 * elapsed,
            noise.heading_std_rad ** 2 + noise.heading_walk_rad ** 2 * elapsed)


def add_odometry_noise(recording: Recording, seed: int = 0, noise: OdomNoise | None = None) -> Recording:
    """A new :class:`~fieldkit.recording.recording.Recording` whose ``state`` table carries the odometry noise.

    The same noise the writers put on ``/vessel/odom`` (same seed, same draws),
    for tests and benchmarks that need a noisy run without writing a bag.
    """
    from dataclasses import asdict

    noise = noise or OdomNoise()
    state = noisy_states(recording.table("state"), noise, seed)
    return recording.with_tables(state=state).with_meta(odom_noise={**asdict(noise), "seed": int(seed)})
