"""Seeded SLAM-like measurement noise on the state of a (simulated) recording.

The sample recordings carry noise on the logged odometry (added by the bag
writers). Tests and the identification benchmark need the same kind of
noise without writing bags, so this module adds it to the ``state`` table
directly, in the internal frame:

* position: a random walk (SLAM drift, ``position_walk_m_per_sqrt_s`` · √t)
  plus white noise (``position_white_m``), independently in x and y;
* heading: white noise (``heading_white_rad``), re-wrapped;
* body velocities u, v: white noise (``velocity_white_mps``); yaw rate r:
  white noise (``yaw_rate_white_radps``).

Defaults: 2 cm white + 5 mm/√s walk on position (≈ 12 cm drift after 10
minutes), 0.01 rad on heading, 0.015 m/s and 0.015 rad/s on the velocities.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from fieldkit.io.recording import Recording
from fieldkit.model.frames import wrap_angle

__all__ = ["OdomNoise", "add_odometry_noise"]


@dataclass(frozen=True)
class OdomNoise:
    """Standard deviations of the odometry noise (see the module docstring)."""

    position_white_m: float = 0.02
    position_walk_m_per_sqrt_s: float = 0.005
    heading_white_rad: float = 0.01
    velocity_white_mps: float = 0.015
    yaw_rate_white_radps: float = 0.015


def add_odometry_noise(recording: Recording, seed: int = 0, noise: OdomNoise | None = None) -> Recording:
    """A new recording whose ``state`` table carries seeded odometry noise (other tables unchanged)."""
    noise = noise or OdomNoise()
    rng = np.random.default_rng(seed)
    state = recording.table("state").copy()
    t = state.index.to_numpy(float)
    n = len(t)
    dt = np.diff(t, prepend=t[0]) if n else t
    for col in ("x", "y"):
        if col in state.columns:
            walk = np.cumsum(rng.standard_normal(n) * noise.position_walk_m_per_sqrt_s * np.sqrt(np.maximum(dt, 0)))
            state[col] = state[col].to_numpy(float) + walk + noise.position_white_m * rng.standard_normal(n)
    if "psi" in state.columns:
        state["psi"] = wrap_angle(state["psi"].to_numpy(float) + noise.heading_white_rad * rng.standard_normal(n))
    for col, sigma in (("u", noise.velocity_white_mps), ("v", noise.velocity_white_mps),
                       ("r", noise.yaw_rate_white_radps)):
        if col in state.columns:
            state[col] = state[col].to_numpy(float) + sigma * rng.standard_normal(n)
    return recording.with_tables(state=state).with_meta(odom_noise={**asdict(noise), "seed": seed})
