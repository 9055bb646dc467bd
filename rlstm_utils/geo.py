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
    la, lo = np.radians(lat0), np.radians(lon0)
    sl, cl, so, co = np.sin(la), np.cos(la), np.sin(lo), np.cos(lo)
    east = np.stack([-so, co, np.zeros_like(so)], -1)
    north = np.stack([-sl * co, -sl * so, cl], -1)
    up = np.stack([cl * co, cl * so, sl], -1)
    return east, north, up


def geodetic_to_enu(lat, lon, alt, lat0, lon0, alt0):
    """Position of (lat, lon, alt) in the local ENU frame at (lat0, lon0, alt0), metres.

    >>> e, n, u = geodetic_to_enu(47.001, 8.0, 500.0, 47.0, 8.0, 500.0)
    >>> round(float(n), 1), round(float(e), 3)
    (111.2, 0.0)
    """
    d = np.stack(to_ecef(lat, lon, alt), -1) - np.stack(to_ecef(lat0, lon0, alt0), -1)
    east, north, up = _rotation(np.asarray(lat0, float), np.asarray(lon0, float))
    return (d * east).sum(-1), (d * north).sum(-1), (d * up).sum(-1)


def enu_to_geodetic(e, n, u, lat0, lon0, alt0):
    """Inverse of :func:`geodetic_to_enu`."""
    east, north, up = _rotation(np.asarray(lat0, float), np.asarray(lon0, float))
    e, n, u = (np.asarray(v, float)[..., None] for v in (e, n, u))
    ecef = np.stack(to_ecef(lat0, lon0, alt0), -1) + e * east + n * north + u * up
    lon, lat, alt = _FROM_ECEF.transform(*np.broadcast_arrays(ecef[..., 0], ecef[..., 1], ecef[..., 2]))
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
