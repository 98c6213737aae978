"""Geodetic fixes -> the internal local plane, through pymap3d (WGS-84).

GPS-only boats, NavSatFix topics and odometry topics whose "position" holds
degrees all end here: latitude/longitude are converted to north/east metres in
the tangent plane at an origin (the first valid fix unless given), which is the
internal frame's (x north, y east). The conversion is pymap3d's
``geodetic2ned`` (exact WGS-84 ellipsoid geometry), not a hand-written
flat-earth formula.
"""

from __future__ import annotations

import numpy as np

from fieldkit.errors import RecordingError

__all__ = ["geodetic_to_local", "local_to_geodetic", "first_valid_origin"]


def first_valid_origin(lat_deg: np.ndarray, lon_deg: np.ndarray) -> tuple[float, float]:
    """(lat0, lon0) of the first finite fix; raises when there is none."""
    lat, lon = np.asarray(lat_deg, float), np.asarray(lon_deg, float)
    ok = np.isfinite(lat) & np.isfinite(lon)
    if not np.any(ok):
        raise RecordingError("no valid geodetic fix (every latitude/longitude is NaN)")
    i = int(np.argmax(ok))
    return float(lat[i]), float(lon[i])


def geodetic_to_local(lat_deg: np.ndarray, lon_deg: np.ndarray, lat0: float, lon0: float,
                      alt_m: np.ndarray | float = 0.0, alt0_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(north, east) metres of WGS-84 fixes in the tangent plane at (lat0, lon0, alt0).

    Args:
        lat_deg, lon_deg: Latitude and longitude [deg]; NaN rows stay NaN.
        lat0, lon0: Origin of the plane [deg].
        alt_m, alt0_m: Ellipsoidal heights [m] of the fixes and the origin
            (a boat's GPS altitude is noisy: the default keeps every fix on the
            origin's height so that altitude noise cannot leak into x, y).

    Returns:
        north, east: Arrays of the input's shape [m] (internal x, y).
    """
    import pymap3d

    lat = np.asarray(lat_deg, float)
    lon = np.asarray(lon_deg, float)
    if not (np.all(np.abs(lat[np.isfinite(lat)]) <= 90.0) and np.all(np.abs(lon[np.isfinite(lon)]) <= 360.0)):
        raise RecordingError("latitude must lie in [-90, 90] and longitude in [-360, 360] degrees")
    alt = np.broadcast_to(np.asarray(alt_m, float), lat.shape)
    north, east, _down = pymap3d.geodetic2ned(lat, lon, alt, lat0, lon0, alt0_m, deg=True)
    return np.asarray(north, float).reshape(lat.shape), np.asarray(east, float).reshape(lat.shape)


def local_to_geodetic(north_m: np.ndarray, east_m: np.ndarray, lat0: float, lon0: float,
                      alt0_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`geodetic_to_local` on the origin's tangent plane: (lat, lon) [deg]."""
    import pymap3d

    n = np.asarray(north_m, float)
    lat, lon, _h = pymap3d.ned2geodetic(n, np.asarray(east_m, float), np.zeros_like(n), lat0, lon0, alt0_m, deg=True)
    return np.asarray(lat, float), np.asarray(lon, float)
