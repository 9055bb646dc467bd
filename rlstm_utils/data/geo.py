"""WGS84 geodesy: geodetic <-> ECEF <-> local East-North-Up (metres).

Uses ``pyproj`` for the ellipsoid (EPSG:4979 lat/lon/h to EPSG:4978 ECEF);
the ENU rotation is the textbook one. All functions are vectorised over
NumPy arrays and broadcast their arguments.
"""
from __future__ import annotations

import numpy as np
from pyproj import Transformer

_TO_ECEF = Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
_FROM_ECEF = Transformer.from_crs("EPSG:4978", "EPSG:4979", always_xy=True)


def to_ecef(lat, lon, alt):
    """Geodetic (degrees, degrees, metres above the ellipsoid) to ECEF metres."""
    lon, lat, alt = np.broadcast_arrays(*(np.asarray(v, float) for v in (lon, lat, alt)))
    x, y, z = _TO_ECEF.transform(lon, lat, alt)
    return np.asarray(x), np.asarray(y), np.asarray(z)


def _rotation(lat0, lon0):
    """The ENU axes at (lat0, lon0) in ECEF, one tuple of components each: ``east``, ``north``, ``up``."""
    la, lo = np.radians(lat0), np.radians(lon0)
    sl, cl, so, co = np.sin(la), np.cos(la), np.sin(lo), np.cos(lo)
    return (-so, co, np.zeros_like(so)), (-sl * co, -sl * so, cl), (cl * co, cl * so, sl)


def geodetic_to_enu(lat, lon, alt, lat0, lon0, alt0):
    """Position of (lat, lon, alt) in the local ENU frame at (lat0, lon0, alt0), metres.

    >>> e, n, u = geodetic_to_enu(47.001, 8.0, 500.0, 47.0, 8.0, 500.0)
    >>> round(float(n), 1), round(float(e), 3)
    (111.2, 0.0)
    """
    x, y, z = to_ecef(lat, lon, alt)
    x0, y0, z0 = to_ecef(lat0, lon0, alt0)
    d = (x - x0, y - y0, z - z0)
    # each axis' dot product written out as NumPy sums a last axis of three, from +0 (the same bits,
    # the sign of a zero included), without building (..., 3) arrays
    return tuple(((0.0 + d[0] * a[0]) + d[1] * a[1]) + d[2] * a[2]
                 for a in _rotation(np.asarray(lat0, float), np.asarray(lon0, float)))


def enu_to_geodetic(e, n, u, lat0, lon0, alt0):
    """Inverse of :func:`geodetic_to_enu`."""
    east, north, up = _rotation(np.asarray(lat0, float), np.asarray(lon0, float))
    e, n, u = (np.asarray(v, float) for v in (e, n, u))
    origin = to_ecef(lat0, lon0, alt0)
    ecef = [((origin[c] + e * east[c]) + n * north[c]) + u * up[c] for c in range(3)]
    lon, lat, alt = _FROM_ECEF.transform(*np.broadcast_arrays(*ecef))
    return np.asarray(lat), np.asarray(lon), np.asarray(alt)


def metres_per_degree(lat):
    """Length of one degree of latitude and of longitude at ``lat`` (WGS84), metres.

    >>> [round(float(v)) for v in metres_per_degree(36.0)]
    [110959, 90164]
    """
    north = geodetic_to_enu(np.asarray(lat, float) + 1e-4, 0.0, 0.0, lat, 0.0, 0.0)[1] / 1e-4
    east = geodetic_to_enu(lat, 1e-4, 0.0, lat, 0.0, 0.0)[0] / 1e-4
    return north, east


def ground_speed(lat, lon, t):
    """Horizontal speed between consecutive points, m/s (first element NaN)."""
    lat, lon, t = (np.asarray(v, float) for v in (lat, lon, t))
    out = np.full(lat.shape, np.nan)
    if len(lat) > 1:
        e, n, _ = geodetic_to_enu(lat[1:], lon[1:], 0.0, lat[:-1], lon[:-1], 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            out[1:] = np.hypot(e, n) / np.diff(t)
    return out


def haversine_m(lat, lon, lat0, lon0) -> np.ndarray:
    """Great-circle distance (m, spherical Earth of radius 6,371 km) from (lat0, lon0).

    >>> round(float(haversine_m(0.0, 179.5, 0.0, -179.5)))   # across the antimeridian: 1 degree
    111195
    """
    p, p0 = np.radians(lat), np.radians(lat0)
    a = np.sin((p - p0) / 2) ** 2 + np.cos(p) * np.cos(p0) * np.sin(np.radians(np.asarray(lon) - lon0) / 2) ** 2
    return 2 * 6_371_000.0 * np.arcsin(np.sqrt(np.clip(a, 0, 1)))
