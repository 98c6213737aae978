"""Geodetic fixes -> local plane: agrees with the WGS-84 geometry to 1 mm within 5 km (issue 11)."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest

from fieldkit.io.geodesy import first_valid_origin, geodetic_to_local, local_to_geodetic

A, F = 6_378_137.0, 1 / 298.257_223_563  # WGS-84
E2 = F * (2 - F)


def ecef(lat_deg, lon_deg, h=0.0):
    """Closed-form geodetic -> ECEF (written here, independent of the code under test)."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = A / np.sqrt(1 - E2 * np.sin(lat) ** 2)
    return np.array([(n + h) * np.cos(lat) * np.cos(lon), (n + h) * np.cos(lat) * np.sin(lon),
                     (n * (1 - E2) + h) * np.sin(lat)])


def ned_reference(lat, lon, lat0, lon0):
    d = ecef(lat, lon) - ecef(lat0, lon0)[:, None]
    p, lam = np.radians(lat0), np.radians(lon0)
    north = -np.sin(p) * np.cos(lam) * d[0] - np.sin(p) * np.sin(lam) * d[1] + np.cos(p) * d[2]
    east = -np.sin(lam) * d[0] + np.cos(lam) * d[1]
    return north, east


@pytest.mark.parametrize("lat0, lon0", [(48.1994, -3.0157), (-33.86, 151.21), (0.0, 0.0), (69.65, 18.96),
                                        (42.36, -71.09)])
def test_local_plane_within_5_km_to_1_mm(lat0, lon0):
    rng = np.random.default_rng(7)
    r = 5000.0 * np.sqrt(rng.uniform(0, 1, 400))
    a = rng.uniform(-np.pi, np.pi, 400)
    lat, lon, _ = pymap3d.ned2geodetic(r * np.cos(a), r * np.sin(a), 0 * r, lat0, lon0, 0.0)
    north, east = geodetic_to_local(lat, lon, lat0, lon0)
    n_ref, e_ref = ned_reference(lat, lon, lat0, lon0)
    assert np.abs(north - n_ref).max() < 1e-3 and np.abs(east - e_ref).max() < 1e-3
    n3, e3, _ = pymap3d.geodetic2ned(lat, lon, 0 * lat, lat0, lon0, 0.0)
    assert np.abs(north - n3).max() < 1e-3 and np.abs(east - e3).max() < 1e-3
    back_lat, back_lon = local_to_geodetic(north, east, lat0, lon0)
    # back on the tangent plane (down = 0), not on the ellipsoid: 2 m below it at 5 km, so ~1.6 mm apart
    assert np.abs(back_lat - lat).max() < 2e-8 and np.abs(back_lon - lon).max() < 4e-8


def test_nan_fixes_and_origin():
    lat = np.array([np.nan, 48.2, 48.2001])
    lon = np.array([np.nan, -3.0, -3.0])
    assert first_valid_origin(lat, lon) == (48.2, -3.0)
    north, east = geodetic_to_local(lat, lon, 48.2, -3.0)
    assert np.isnan(north[0]) and north[1] == pytest.approx(0.0, abs=1e-9)
    assert north[2] == pytest.approx(11.1195, abs=1e-3) and abs(east[2]) < 1e-3  # 1e-4 deg of latitude


def test_out_of_range_degrees_raise():
    from fieldkit.errors import RecordingError

    with pytest.raises(RecordingError, match="latitude must lie in"):
        geodetic_to_local(np.array([120.0]), np.array([0.0]), 0.0, 0.0)
    with pytest.raises(RecordingError, match="no valid geodetic fix"):
        first_valid_origin(np.array([np.nan]), np.array([np.nan]))
