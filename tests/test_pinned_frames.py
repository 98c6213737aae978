"""Frames and geodesy pinned by independent answers.

The GPS local plane (``fieldkit.io.geodesy.geodetic_to_local``, what a
NavSatFix becomes on import; it calls pymap3d, so it is pinned here by
published ellipsoid lengths rather than by pymap3d itself, and in
``test_geodesy.py`` by closed-form WGS-84). The ENU/FLU -> internal conversions are checked on cases worked out
by hand from DESIGN §2 (x_int = y_enu, y_int = x_enu, ψ_int = π/2 − ψ_enu,
v_int = −v_flu, r_int = −r_flu).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fieldkit.io.geodesy import geodetic_to_local as local_plane
from fieldkit.model.frames import enu_to_internal, internal_to_enu, quaternion_from_yaw, wrap_angle, yaw_from_quaternion


def test_gps_local_plane_one_arcsecond_on_the_ellipsoid():
    # at 45° N one arc-second of latitude is 30.870 m on WGS-84 (30.922 m on a 6378.137 km sphere),
    # one arc-second of longitude 21.902 m (21.865 m on that sphere)
    north, east = local_plane(np.array([45.0 + 1 / 3600, 45.0]), np.array([7.0, 7.0 + 1 / 3600]), 45.0, 7.0)
    # (exact NED: a point due east lies d²/2R ≈ 0.04 mm below the tangent plane's east axis, hence 1e-4 m)
    assert north[0] == pytest.approx(30.870, abs=0.002) and east[0] == pytest.approx(0.0, abs=1e-4)
    assert east[1] == pytest.approx(21.902, abs=0.002) and north[1] == pytest.approx(0.0, abs=1e-4)


def test_gps_origin_is_zero_and_axes_point_north_and_east():
    north, east = local_plane(np.array([10.0, 10.001, 10.0]), np.array([20.0, 20.0, 20.001]), 10.0, 20.0)
    assert north[0] == 0.0 and east[0] == 0.0
    assert north[1] > 100 and abs(east[1]) < 1e-3  # north of the origin: +x (north)
    assert east[2] > 100 and abs(north[2]) < 1e-3  # east of the origin: +y (east)


def test_enu_to_internal_by_hand():
    # a boat at ENU (3 east, 4 north) heading east (ψ_enu = 0) drifting to its port side (v_flu = +0.2)
    # and turning left (r_flu = +0.1): internal x (north) = 4, y (east) = 3, ψ = π/2 (east, clockwise
    # from north), v = −0.2 (to port = negative starboard), r = −0.1 (anticlockwise)
    x, y, psi, u, v, r = enu_to_internal(3.0, 4.0, 0.0, 0.5, 0.2, 0.1)
    assert (float(x), float(y), float(u), float(v), float(r)) == (4.0, 3.0, 0.5, -0.2, -0.1)
    assert float(psi) == pytest.approx(math.pi / 2)
    # heading north-west in ENU (3π/4) is 315° = −π/4 in the internal frame
    assert float(enu_to_internal(0, 0, 3 * math.pi / 4, 0, 0, 0)[2]) == pytest.approx(-math.pi / 4)
    # and back
    back = internal_to_enu(4.0, 3.0, math.pi / 2, 0.5, -0.2, -0.1)
    np.testing.assert_allclose([float(b) for b in back], [3.0, 4.0, 0.0, 0.5, 0.2, 0.1], atol=1e-15)


def test_wrap_angle_range_and_quaternion_yaw():
    angles = np.array([-math.pi, math.pi, 3 * math.pi / 2, -3 * math.pi / 2, 7.0, 0.0])
    np.testing.assert_allclose(wrap_angle(angles), [-math.pi, -math.pi, -math.pi / 2, math.pi / 2,
                                                    7.0 - 2 * math.pi, 0.0], atol=1e-12)
    # yaw 90° about z: q = (0, 0, sin 45°, cos 45°)
    qx, qy, qz, qw = quaternion_from_yaw(math.pi / 2)
    np.testing.assert_allclose([qx, qy, qz, qw], [0, 0, math.sqrt(0.5), math.sqrt(0.5)], atol=1e-15)
    assert float(yaw_from_quaternion(0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5))) == pytest.approx(math.pi / 2)
    # a quaternion with roll and pitch: yaw of R = Rz(0.7) Ry(0.2) Rx(0.1) is 0.7 (ZYX Euler angles)
    cr, sr, cp, sp, cy, sy = (f(a / 2) for a in (0.1, 0.2, 0.7) for f in (math.cos, math.sin))
    q = (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
         cr * cp * cy + sr * sp * sy)
    assert float(yaw_from_quaternion(*q)) == pytest.approx(0.7, abs=1e-12)


def test_conversions_return_floats_for_integer_input():
    # integer positions (e.g. from a hand-written table) must come back as float arrays, so that the negated
    # velocities and headings are not integer-truncated downstream
    for out in (enu_to_internal(3, 4, 0, 1, 2, 3), internal_to_enu(3, 4, 0, 1, 2, 3)):
        assert all(np.asarray(v).dtype == np.float64 for v in out)
    assert all(np.asarray(q).dtype == np.float64 for q in quaternion_from_yaw(np.array([0, 1])))
