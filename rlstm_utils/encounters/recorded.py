"""A recorded ADS-B collection as a feed for ``follow``, and its truth from its own future positions.

STCA acceptance tests replay recorded traffic through the alerting system and judge each alert against
what the aircraft then did. :func:`read` turns a ``traffic`` collection (e.g. ``traffic.data.samples``'
``switzerland``: airliners en route, one report every 10 s) into the tidy schema; :func:`truth` resamples
every flight on a common time grid, within its own reports and never across a silence longer than
``max_gap_s``, compares every pair aloft at each grid time (haversine horizontal distance, altitude
difference) and keeps, as :func:`.scenario.truth` does, each pair that lost separation or came within
``k`` times the minima -- the columns :func:`.alert_classes.classify` reads.
"""
from __future__ import annotations

import logging

import numpy as np
import pandas as pd

from ..core.errors import DataError
from ..feeds.sbs import FEET, FPM, KNOT, hex_idents

log = logging.getLogger(__name__)

EARTH_M = 6_371_008.8        # mean Earth radius (haversine)
SPLIT_S = 600.0              # a silence this long starts a new flight, as ``traffic`` iterates a collection
COLUMNS = ("timestamp", "icao24", "callsign", "latitude", "longitude", "altitude")
TOL_M = 1e-6                 # separations are compared this much short of the minima: 36,000 ft - 35,000 ft
                             # in metres is 304.8 - 7e-13, which must not be a loss at a 1,000 ft minimum
TRUTH = ["a", "b", "a_hex", "b_hex", "planned", "los", "los_start", "los_end", "t_cpa", "h_cpa_m", "v_cpa_m",
         "pattern_a", "pattern_b"]


def read(data, flights: int | None = None, split_s: float = SPLIT_S) -> pd.DataFrame:
    """A ``traffic`` collection (a ``Traffic`` or its ``.data`` frame) in the tidy schema: ``traj_id`` =
    ``flight_id`` (callsign, icao24 and a count, one per (icao24, callsign) split at silences longer than
    ``split_s``), ``t`` seconds from the midnight (UTC) before the first report, ``lat``, ``lon``, ``alt``
    metres, and ``icao24``, ``callsign``, ``speed_ms`` (ground speed), ``track_deg``, ``vrate_ms`` where the
    collection has them (:func:`rlstm_utils.feeds.sbs.to_sbs` writes them as velocity messages).
    ``flights``: only the first so many flights (by first report). Rows without a finite position or
    altitude are dropped and counted in the log."""
    df = getattr(data, "data", data)
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise DataError(f"the collection lacks columns {missing}")
    df = df.sort_values(["icao24", "callsign", "timestamp"], kind="stable").reset_index(drop=True)
    ts = pd.to_datetime(df.timestamp, utc=True)
    t = (ts - ts.min().floor("D")).dt.total_seconds().to_numpy(float)
    same = (df.icao24.to_numpy() == np.roll(df.icao24.to_numpy(), 1)) \
        & (df.callsign.to_numpy() == np.roll(df.callsign.to_numpy(), 1))
    same[0] = False
    new = ~same | (np.diff(t, prepend=-np.inf) > split_s)
    part = np.cumsum(new) - 1
    count = pd.Series(new).groupby([df.icao24, df.callsign]).cumsum().to_numpy() - 1
    names = [f"{str(c).strip() or 'NONE'}_{i}_{k}" for c, i, k in zip(df.callsign, df.icao24, count)]
    out = pd.DataFrame({"traj_id": names, "flight_id": names, "t": t, "lat": df.latitude.to_numpy(float),
                        "lon": df.longitude.to_numpy(float), "alt": df.altitude.to_numpy(float) * FEET,
                        "icao24": df.icao24.astype(str).to_numpy(), "callsign": df.callsign.astype(str).to_numpy(),
                        "part": part})
    for name, col, unit in (("speed_ms", "groundspeed", KNOT), ("track_deg", "track", 1.0),
                            ("vrate_ms", "vertical_rate", FPM)):
        if col in df.columns:
            out[name] = df[col].to_numpy(float) * unit
    ok = np.isfinite(out[["t", "lat", "lon", "alt"]].to_numpy()).all(1)
    if not ok.all():
        log.warning("dropped %d reports without a finite time, position or altitude", int((~ok).sum()))
        out = out[ok]
    if flights is not None:
        first = out.groupby("part").t.min().sort_values(kind="stable").index[:flights]
        out = out[out.part.isin(first)]
    return out.drop(columns="part").sort_values(["t", "traj_id"], kind="stable").reset_index(drop=True)


def resample(df: pd.DataFrame, dt: float = 5.0, max_gap_s: float = 30.0) -> pd.DataFrame:
    """Every flight at the multiples of ``dt`` within its reports, linearly interpolated between the two
    reports around each (never across a silence longer than ``max_gap_s``): ``traj_id``, ``k`` (the grid
    index, time ``k * dt``), ``lat``, ``lon``, ``alt``."""
    d = df.sort_values(["traj_id", "t"], kind="stable")
    tid = d.traj_id.to_numpy(str)
    t = d.t.to_numpy(float)
    xyz = d[["lat", "lon", "alt"]].to_numpy(float)
    nxt = np.flatnonzero(tid[:-1] == tid[1:])                 # report i and its successor i + 1, same flight
    span = t[nxt + 1] - t[nxt]
    nxt = nxt[(span > 0) & (span <= max_gap_s)]
    lo = np.ceil(t[nxt] / dt).astype(np.int64)               # grid points in [t_i, t_i+1): half-open, so
    hi = np.ceil(t[nxt + 1] / dt).astype(np.int64)           # a point on a report is counted once
    n = hi - lo
    seg = np.repeat(nxt, n)
    k = np.repeat(lo, n) + np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    last = np.r_[tid[1:] != tid[:-1], True]                  # a flight's last report, when it lies on the grid
    on = last & (np.abs(t / dt - np.round(t / dt)) < 1e-9)
    w = ((k * dt - t[seg]) / (t[seg + 1] - t[seg]))[:, None]
    pts = xyz[seg] + w * (xyz[seg + 1] - xyz[seg])
    out = pd.DataFrame({"traj_id": np.r_[tid[seg], tid[on]], "k": np.r_[k, np.round(t[on] / dt).astype(np.int64)],
                        "lat": np.r_[pts[:, 0], xyz[on, 0]], "lon": np.r_[pts[:, 1], xyz[on, 1]],
                        "alt": np.r_[pts[:, 2], xyz[on, 2]]})
    return out.drop_duplicates(["traj_id", "k"]).sort_values(["k", "traj_id"], kind="stable").reset_index(drop=True)


def haversine(lat1, lon1, lat2, lon2):
    """Great-circle distance in metres on the sphere of radius :data:`EARTH_M`."""
    p1, p2 = np.radians(lat1), np.radians(lat2)
    a = np.sin((p2 - p1) / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin(np.radians(lon2 - lon1) / 2) ** 2
    return 2 * EARTH_M * np.arcsin(np.sqrt(np.clip(a, 0.0, 1.0)))


def pair_samples(grid: pd.DataFrame, min_h: float, min_v: float, k: float = 3.0) -> pd.DataFrame:
    """Every pair of flights at every grid time both are on (``grid``: :func:`resample`), kept where the pair is
    within ``k`` times the minima: ``a`` < ``b``, ``k``, ``h``, ``v`` (metres) and ``sev`` = max(h / min_h, v / min_v)
    (separations :data:`TOL_M` longer: rounding is no loss)."""
    names = grid.traj_id.to_numpy(str)
    kk = grid.k.to_numpy(np.int64)
    lat, lon, alt = (grid[c].to_numpy(float) for c in ("lat", "lon", "alt"))
    start = np.searchsorted(kk, kk, side="left")
    size = np.searchsorted(kk, kk, side="right") - start
    parts = []
    for d in range(1, int(size.max(initial=1))):             # each sample with the one d places after it
        i = np.flatnonzero(np.arange(len(kk)) + d < start + size)
        j = i + d
        v = np.abs(alt[i] - alt[j])
        near = v < k * min_v
        i, j, v = i[near], j[near], v[near]
        h = haversine(lat[i], lon[i], lat[j], lon[j])
        sev = np.maximum((h + TOL_M) / min_h, (v + TOL_M) / min_v)
        keep = sev < k
        parts.append((i[keep], j[keep], h[keep], v[keep], sev[keep]))
    i, j, h, v, sev = (np.concatenate([p[c] for p in parts]) if parts else np.zeros(0) for c in range(5))
    i, j = i.astype(int), j.astype(int)
    return pd.DataFrame({"a": names[i], "b": names[j], "k": kk[i], "h": h, "v": v, "sev": sev})


def truth(df: pd.DataFrame, min_h: float, min_v: float, dt: float = 5.0, max_gap_s: float = 30.0,
          k: float = 3.0) -> pd.DataFrame:
    """One row per pair of flights that came within ``k`` times the minima on the ``dt`` grid of
    :func:`resample`: ``a``, ``b``, ``a_hex``, ``b_hex`` (:func:`rlstm_utils.feeds.sbs.hex_idents` of ``traj_id``, as
    :func:`rlstm_utils.feeds.sbs.write_sbs` writes them), ``planned`` (``none``), ``los`` (h < ``min_h`` and v <
    ``min_v``
    at a grid time), ``los_start`` and ``los_end`` (its first and last grid time), the closest approach
    ``t_cpa`` (the least max(h / min_h, v / min_v)), ``h_cpa_m``, ``v_cpa_m`` -- the columns of
    :func:`.scenario.truth` -- and ``pattern_a``, ``pattern_b`` (``recorded``) for :func:`.operating.table`."""
    s = pair_samples(resample(df, dt, max_gap_s), min_h, min_v, k)
    if not len(s):
        return pd.DataFrame(columns=TRUTH)
    s["t"] = s.k * dt
    g = s.groupby(["a", "b"], sort=True)
    cpa = s.loc[s.sev.groupby([s.a, s.b]).idxmin().to_numpy()].set_index(["a", "b"])
    loss = s[s.sev < 1].groupby(["a", "b"]).t.agg(["min", "max"])
    out = pd.DataFrame(index=g.size().index).join(cpa[["t", "h", "v"]]).join(loss).reset_index()
    idents = hex_idents(df.traj_id.unique())
    return pd.DataFrame({"a": out.a, "b": out.b, "a_hex": out.a.map(idents), "b_hex": out.b.map(idents),
                         "planned": "none", "los": out["min"].notna(), "los_start": out["min"].astype(float),
                         "los_end": out["max"].astype(float), "t_cpa": out.t.astype(float),
                         "h_cpa_m": out.h.astype(float), "v_cpa_m": out.v.astype(float),
                         "pattern_a": "recorded", "pattern_b": "recorded"}, columns=TRUTH)


def flight_hours(df: pd.DataFrame) -> float:
    """The hours flown: each flight from its first report to its last."""
    span = df.groupby("traj_id").t.agg(["min", "max"])
    return float((span["max"] - span["min"]).sum() / 3600.0)


__all__ = ["flight_hours", "haversine", "pair_samples", "read", "resample", "truth"]
