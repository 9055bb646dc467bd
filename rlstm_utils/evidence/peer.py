"""A peer on the same feed: BlueSky's own conflict detection, as an ADS-B ground system would run it.

BlueSky's ``StateBased`` detector (``bluesky.traffic.asas.statebased``: every pair's closest point of
approach on straight lines, a conflict when both the horizontal and the vertical protection zone would be
entered within the look-ahead) is the state-based detection most open simulators and many tactical
tools use. Here it reads the *same SBS feed* that ``follow`` reads -- each aircraft's latest ``MSG,3``
position and ``MSG,4`` velocity (where a feed has none, the velocity between its last two positions) --
once a second, with each state moved to the cycle's time along its velocity; its conflict pairs go
through the project's :class:`~rlstm_utils.surveillance.conflicts.AlertBook`, so its alert records open,
update and close by the same rules as ``follow``'s and are scored by the same classes. Protection
zones are the project's minima (50 m, 15 m), the look-ahead ``follow``'s longest (30 s): no setting is
tuned on any encounter set.
"""
from __future__ import annotations

import contextlib
import io
import time
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from ..data import geo
from ..feeds import sbs
from ..surveillance.conflicts import AlertBook, AlertConfig


@dataclass(frozen=True)
class PeerConfig:
    min_h_m: float = 50.0
    min_v_m: float = 15.0
    lookahead_s: float = 30.0
    cycle_s: float = 1.0
    max_age_s: float = 10.0        # a state older than this is not used (and its alerts close)


def _detect():
    with contextlib.redirect_stdout(io.StringIO()):      # BlueSky announces its plugins and models on import
        from bluesky.traffic.asas.statebased import StateBased
    return StateBased.detect


def _states(positions: dict, velocities: dict, now: float, max_age: float):
    """(idents, lat, lon, alt, gs, trk, vs) of the aircraft with a position at most ``max_age`` old and a
    velocity, each moved to ``now`` along it."""
    ids, rows = [], []
    for ident, (t, lat, lon, alt, prev) in positions.items():
        if now - t > max_age:
            continue
        v = velocities.get(ident)
        if v is None and prev is not None:          # no MSG,4: the velocity between its last two positions
            t0, lat0, lon0, alt0 = prev
            if t - t0 > 0:
                e, n, u = geo.geodetic_to_enu(np.array([lat]), np.array([lon]), np.array([alt]), lat0, lon0, alt0)
                v = (float(np.hypot(e[0], n[0]) / (t - t0)), float(np.degrees(np.arctan2(e[0], n[0])) % 360),
                     float(u[0] / (t - t0)))
        if v is None:
            continue
        gs, trk, vs = v
        dt = now - t
        de, dn = gs * np.sin(np.radians(trk)) * dt, gs * np.cos(np.radians(trk)) * dt
        la, lo, _ = geo.enu_to_geodetic(np.array([de]), np.array([dn]), 0.0, lat, lon, 0.0)
        ids.append(ident)
        rows.append((la[0], lo[0], alt + vs * dt, gs, trk, vs))
    return ids, np.array(rows, float).reshape(-1, 6)


def detect(sbs_path, config: PeerConfig | None = None) -> tuple[list, dict]:
    """BlueSky's detector over the feed in ``sbs_path``: (alert records as the alert book writes them,
    timing: ``cycles`` and ``detect_s_mean``/``detect_s_p99`` per cycle, ``max_aircraft`` per cycle)."""
    c = config or PeerConfig()
    detect_fn = _detect()
    book = AlertBook(AlertConfig(min_h_m=c.min_h_m, min_v_m=c.min_v_m), keep=10 ** 9)
    positions: dict = {}
    velocities: dict = {}
    times, most = [], 0
    next_cycle = None

    def cycle(now):
        nonlocal most
        ids, s = _states(positions, velocities, now, c.max_age_s)
        found = []
        if len(ids) >= 2:
            own = SimpleNamespace(ntraf=len(ids), id=ids, lat=s[:, 0], lon=s[:, 1], alt=s[:, 2], gs=s[:, 3],
                                  trk=s[:, 4], vs=s[:, 5])
            t0 = time.perf_counter()
            pairs = detect_fn(None, own, own, np.full(len(ids), c.min_h_m), np.full(len(ids), c.min_v_m),
                              np.full(len(ids), c.lookahead_s))[0]
            times.append(time.perf_counter() - t0)
            most = max(most, len(ids))
            found = [{"a": a, "b": b, "t": now, "probability": None} for a, b in {tuple(sorted(p)) for p in pairs}]
        book.observe(now, found)
        gone = [k for k, (t, *_rest) in positions.items() if now - t > c.max_age_s]
        if gone:
            book.drop(gone, now)
            for k in gone:
                positions.pop(k, None)
                velocities.pop(k, None)

    with open(sbs_path, "rb") as f:
        for rec in sbs.parse(f):
            if isinstance(rec, sbs.Callsign):
                continue
            if next_cycle is None:
                next_cycle = np.ceil(rec.t / c.cycle_s) * c.cycle_s
            while rec.t > next_cycle:
                cycle(next_cycle)
                next_cycle += c.cycle_s
            if isinstance(rec, sbs.Position):
                old = positions.get(rec.hex)
                positions[rec.hex] = (rec.t, rec.lat, rec.lon, rec.alt, old[:4] if old else None)
            elif isinstance(rec, sbs.Velocity) and np.isfinite([rec.speed, rec.track, rec.vrate]).all():
                velocities[rec.hex] = (rec.speed, rec.track, rec.vrate)
    if next_cycle is not None:
        cycle(next_cycle)
        book.close_all(next_cycle)
    ms = np.asarray(times)
    timing = {"cycles": len(ms), "detect_s_mean": float(ms.mean()) if len(ms) else None,
              "detect_s_p99": float(np.percentile(ms, 99)) if len(ms) else None, "max_aircraft": most}
    return list(book.written), timing


__all__ = ["PeerConfig", "detect"]
