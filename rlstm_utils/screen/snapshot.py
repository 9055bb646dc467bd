"""What the screen shows, read from a running :class:`~rlstm_utils.surveillance.service.Service` in its own thread.

:func:`take` copies the service's state into plain JSON-ready values -- the web server never touches the live
service, so a slow browser can stall nothing. Per track: identity, callsign, position, altitude, speed, heading,
the age of its last report and a short trail; per predicted track (those in an alert, or one asked for): its
predicted positions at the predictor's look-aheads with the radius of the spread the probe uses there.

:func:`aircraft_from` and :func:`receiver_from` make readsb's ``data/aircraft.json`` and ``data/receiver.json``
(its field names and units: feet, knots, degrees, seconds), so that tar1090 can be pointed at ``follow``.
"""
from __future__ import annotations

import math
import time
from itertools import islice

import numpy as np

from ..surveillance.tracks import metres_per_degree

TRAIL = 8                   # points of each track's trail (its latest kept reports)
R95 = math.sqrt(-2.0 * math.log(0.05))   # 2.45: a 2-D isotropic Gaussian's 95 % radius, in sigmas
FT, KT = 0.3048, 0.514444


def _heading(x: np.ndarray) -> np.ndarray:
    """Track angle (degrees clockwise from north) of each row's last step; NaN where it did not move."""
    p, q = x[:, -2], x[:, -1]
    ky, kx = metres_per_degree(q[:, 0])
    de, dn = (q[:, 1] - p[:, 1]) * kx, (q[:, 0] - p[:, 0]) * ky
    out = np.degrees(np.arctan2(de, dn)) % 360.0
    return np.where(np.hypot(de, dn) > 0, out, np.nan)


def _r(v, nd=1):
    return None if v is None or not np.isfinite(v) else round(float(v), nd)


def _values(x, nd: int) -> list:
    """A column as JSON numbers rounded to ``nd`` decimals, None where not finite."""
    x = np.round(np.asarray(x, float), nd)
    return [v if v == v and abs(v) != np.inf else None for v in x.tolist()]


def tracks(service, stale_s: float = 10.0) -> dict:
    """Every active track, as columns (one list per field, a track per index: a tenth of the bytes of one object
    per track, built without a Python loop over the fields): ``hex``, ``call``, ``lat``, ``lon``, ``alt_m``,
    ``speed_ms`` (reported, else its last step's), ``heading`` (degrees), ``age_s`` (feed seconds since its last
    kept report), ``stale`` (past ``stale_s``), ``frozen``, and ``trail_lat`` / ``trail_lon`` (its last ``TRAIL``
    kept reports, oldest first; a track with fewer repeats its first)."""
    tr = service.tracks
    slots = tr.active()
    if not len(slots):
        return no_tracks()
    X, T = tr.windows(slots, TRAIL, pad=True)
    now = service.now if np.isfinite(service.now) else float(T[:, -1].max())
    speed = np.where(tr.reported_speed[slots] > 0, tr.reported_speed[slots], tr.own_speed[slots])
    age = now - T[:, -1]
    return {"hex": [tr.hex_of[s] for s in slots.tolist()], "call": [tr.callsign[s].strip() for s in slots.tolist()],
            "lat": _values(X[:, -1, 0], 6), "lon": _values(X[:, -1, 1], 6), "alt_m": _values(X[:, -1, 2], 1),
            "speed_ms": _values(speed, 1), "heading": _values(_heading(X), 0), "age_s": _values(age, 1),
            "stale": (age > stale_s).tolist(), "frozen": tr.frozen[slots].tolist(),
            "trail_lat": np.round(X[..., 0], 5).tolist(), "trail_lon": np.round(X[..., 1], 5).tolist()}


COLUMNS = ("hex", "call", "lat", "lon", "alt_m", "speed_ms", "heading", "age_s", "stale", "frozen", "trail_lat",
           "trail_lon")


def no_tracks() -> dict:
    return {k: [] for k in COLUMNS}


def rows(columns: dict) -> list[dict]:
    """:func:`tracks`' columns as one dict per track."""
    keys = list(columns)
    return [dict(zip(keys, values)) for values in zip(*columns.values())]


def predictions(service, idents) -> dict:
    """Predicted paths of the tracks ``idents`` (hex) that have a current prediction: per hex, rows of
    ``[seconds after its last report, lat, lon, alt (m), radius (m)]``, the last report first (look-ahead 0). The
    radius is what the probe inflates there: the probability probe's 95 % horizontal radius (2.45 sigma of the
    track's calibrated spread), or the radius probe's calibrated error radius."""
    tr, n = service.tracks, service._size
    slots = [tr.slot_of.get(h) for h in idents]
    slots = np.array([s for s in slots if s is not None and s < n and service.pred_ok[s]
                      and service.pred_version[s] == tr.version[s]], int)
    if not len(slots) or tr.grid.origin is None:
        return {}
    tau = service.pred_tau[slots]                                       # (N, H) seconds after the last report
    lat, lon = tr.grid.latlon(service.pred_xyz[slots, :, 0], service.pred_xyz[slots, :, 1])
    last_lat, last_lon = tr.grid.latlon(service.pred_last[slots, 0], service.pred_last[slots, 1])
    radius = np.zeros(tau.shape)
    for k in np.unique(service.pred_name[slots]):
        m = service.pred_name[slots] == k
        name = service.names[k]
        if service.config.probe == "probability" and name in service.spread:
            gh, _ = service.spread[name].sigma(tau[m], service.pred_sh[slots][m], service.pred_sv[slots][m])
            radius[m] = R95 * gh
        elif name in service.radius:
            radius[m] = service.radius[name].at(tau[m])[0]
    out = {}
    for k, s in enumerate(slots.tolist()):
        rows = [[0.0, round(float(last_lat[k]), 6), round(float(last_lon[k]), 6),
                 round(float(service.pred_last[s, 2]), 1), 0.0]]
        rows += [[round(float(tau[k, h]), 1), round(float(lat[k, h]), 6), round(float(lon[k, h]), 6),
                  round(float(service.pred_xyz[s, h, 2]), 1), round(float(radius[k, h]), 1)]
                 for h in range(tau.shape[1])]
        out[tr.hex_of[s]] = rows
    return out


def status(service, recent: int = 5000) -> dict:
    """The status strip: reports per second since the start, latency p50/p99 of the last ``recent`` reports (ms),
    tracks, alerts open, the feed silent or not, drops by reason."""
    wall = time.perf_counter() - service.started
    lat = np.fromiter(islice(reversed(service.latency), recent), float) * 1e3    # the newest, not a copy of 200,000
    q = np.percentile(lat, [50, 99]).round(1).tolist() if len(lat) else [None, None]
    return {"feed_time": service.now if np.isfinite(service.now) else None,
            "reports": service.stats["reports"], "messages": service.stats["messages"],
            "reports_per_s": round(service.stats["reports"] / wall, 1) if wall > 0 else None,
            "latency_p50_ms": q[0], "latency_p99_ms": q[1], "tracks": len(service.tracks),
            "alerts_open": len(service.alerts.open),
            "feed_silent": bool(time.perf_counter() - service.last_data > service.config.silent_after_s),
            "skipped": dict(sorted(service.skipped.items())), "probe": service.config.probe,
            "origin": None if service.tracks.grid.origin is None else list(service.tracks.grid.origin),
            "grid_m": service.tracks.grid.g_m}


def aircraft_from(tracks_: dict, status_: dict) -> dict:
    """readsb's ``data/aircraft.json`` from a snapshot's :func:`tracks` and :func:`status`: ``now`` (UNIX s),
    ``messages``, and per aircraft ``hex``, ``flight`` (8 characters, space-padded), ``alt_geom`` (ft: the feed's
    altitude), ``gs`` (kt), ``track`` (deg), ``lat``, ``lon``, ``seen`` and ``seen_pos`` (s since its last
    report); no per-aircraft message count (none is kept)."""
    aircraft = []
    for t in rows(tracks_):
        a = {"hex": t["hex"].lower(), "lat": t["lat"], "lon": t["lon"], "seen": t["age_s"], "seen_pos": t["age_s"]}
        if t["call"]:
            a["flight"] = t["call"].ljust(8)
        if t["alt_m"] is not None:
            a["alt_geom"] = int(round(t["alt_m"] / FT))
        if t["speed_ms"] is not None:
            a["gs"] = round(t["speed_ms"] / KT, 1)
        if t["heading"] is not None:
            a["track"] = t["heading"]
        aircraft.append(a)
    now = status_["feed_time"] if status_["feed_time"] is not None else time.time()
    return {"now": round(float(now), 1), "messages": int(status_["messages"]), "aircraft": aircraft}


def receiver_from(status_: dict, refresh_ms: int = 1000) -> dict:
    """readsb's ``data/receiver.json``: version, refresh (ms), history (0: none kept) and the site (the origin)."""
    out = {"version": "rlstm_utils follow", "refresh": refresh_ms, "history": 0}
    if status_["origin"] is not None:
        out["lat"], out["lon"] = round(status_["origin"][0], 4), round(status_["origin"][1], 4)
    return out


__all__ = ["COLUMNS", "R95", "aircraft_from", "no_tracks", "predictions", "receiver_from", "rows", "status", "tracks"]
