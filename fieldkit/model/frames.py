"""Angle wrapping and the ENU/FLU <-> internal (NED-style/FRD) conversions (DESIGN §2)."""

from __future__ import annotations

import numpy as np

__all__ = ["wrap_angle", "enu_to_internal", "internal_to_enu", "yaw_from_quaternion", "quaternion_from_yaw"]


def wrap_angle(angle):
    """Wrap an angle (scalar or array) to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def enu_to_internal(x_enu, y_enu, psi_enu, u_flu, v_flu, r_flu):
    """Convert a pose in ENU and a twist in FLU to the internal frame.

    Returns ``(x, y, psi, u, v, r)`` with x north, y east, psi clockwise from
    north, v to starboard and r clockwise.
    """
    return (np.asarray(y_enu, float), np.asarray(x_enu, float), wrap_angle(np.pi / 2 - np.asarray(psi_enu, float)),
            np.asarray(u_flu, float), -np.asarray(v_flu, float), -np.asarray(r_flu, float))


def internal_to_enu(x, y, psi, u, v, r):
    """Inverse of :func:`enu_to_internal`: ``(x_enu, y_enu, psi_enu, u_flu, v_flu, r_flu)``."""
    return (np.asarray(y, float), np.asarray(x, float), wrap_angle(np.pi / 2 - np.asarray(psi, float)),
            np.asarray(u, float), -np.asarray(v, float), -np.asarray(r, float))


def yaw_from_quaternion(qx, qy, qz, qw):
    """Yaw (rotation about z) of a quaternion, vectorised."""
    qx, qy, qz, qw = (np.asarray(q, float) for q in (qx, qy, qz, qw))
    return np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def quaternion_from_yaw(yaw):
    """Quaternion ``(qx, qy, qz, qw)`` of a pure rotation about z."""
    yaw = np.asarray(yaw, float)
    zero = np.zeros_like(yaw)
    return zero, zero, np.sin(yaw / 2.0), np.cos(yaw / 2.0)
