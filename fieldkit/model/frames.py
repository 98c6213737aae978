"""Frames (DESIGN §2): angle wrapping and the conversions between them.

ENU/FLU <-> internal (NED-style/FRD) poses and twists, inertial -> body
velocities. Geodetic fixes go through :mod:`fieldkit.io.geodesy` (pymap3d).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["wrap_angle", "enu_to_internal", "internal_to_enu", "yaw_from_quaternion", "quaternion_from_yaw",
           "world_to_body"]


def wrap_angle(angle: ArrayLike) -> Any:
    """Wrap an angle (scalar or array) to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def enu_to_internal(x_enu: ArrayLike, y_enu: ArrayLike, psi_enu: ArrayLike, u_flu: ArrayLike, v_flu: ArrayLike,
                    r_flu: ArrayLike) -> tuple[np.ndarray, ...]:
    """Convert a pose in ENU and a twist in FLU to the internal frame.

    Returns ``(x, y, psi, u, v, r)`` with x north, y east, psi clockwise from
    north, v to starboard and r clockwise.
    """
    return (np.asarray(y_enu, float), np.asarray(x_enu, float), wrap_angle(np.pi / 2 - np.asarray(psi_enu, float)),
            np.asarray(u_flu, float), -np.asarray(v_flu, float), -np.asarray(r_flu, float))


def internal_to_enu(x: ArrayLike, y: ArrayLike, psi: ArrayLike, u: ArrayLike, v: ArrayLike,
                    r: ArrayLike) -> tuple[np.ndarray, ...]:
    """Inverse of :func:`enu_to_internal`: ``(x_enu, y_enu, psi_enu, u_flu, v_flu, r_flu)``."""
    return (np.asarray(y, float), np.asarray(x, float), wrap_angle(np.pi / 2 - np.asarray(psi, float)),
            np.asarray(u, float), -np.asarray(v, float), -np.asarray(r, float))


def yaw_from_quaternion(qx: ArrayLike, qy: ArrayLike, qz: ArrayLike, qw: ArrayLike) -> np.ndarray:
    """Yaw (rotation about z) of a quaternion, vectorised."""
    qx, qy, qz, qw = (np.asarray(q, float) for q in (qx, qy, qz, qw))
    return np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def quaternion_from_yaw(yaw: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Quaternion ``(qx, qy, qz, qw)`` of a pure rotation about z."""
    yaw = np.asarray(yaw, float)
    zero = np.zeros_like(yaw)
    return zero, zero, np.sin(yaw / 2.0), np.cos(yaw / 2.0)


def world_to_body(vn: ArrayLike, ve: ArrayLike, psi: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Inertial (north, east) velocity -> body (surge, sway) for heading ``psi`` (internal frame)."""
    c, s = np.cos(psi), np.sin(psi)
    vn, ve = np.asarray(vn), np.asarray(ve)
    return c * vn + s * ve, -s * vn + c * ve


