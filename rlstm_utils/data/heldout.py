"""Held-out final-check data: never used for training, tuning or model selection.

Two sets, both in the tidy schema of :mod:`rlstm_utils.data.schema`:

* :func:`heldout_real` -- recorded ADS-B (OpenSky Network) from the samples
  bundled with ``traffic`` that ``adsb-real`` (:data:`rlstm_utils.data.sources.EMS_SAMPLES`
  and :data:`~rlstm_utils.data.sources.COLLECTIONS`) never reads: navaid-calibration
  flights on five continents, gliders, aerial surveys, TV-relay aircraft and
  fire-fighting aircraft. Returned **raw**: cleaning is the evaluator's job.
* :func:`geometry_cases` -- synthetic trajectories with known truth that
  stress the geometry: the antimeridian, both poles, a steady turn, a climb,
  a hover, irregular report intervals.

The real samples are **not** the ~1 s rate of ``adsb-real``; measured report
intervals (median, 90th percentile, per flight; ``python -m rlstm_utils`` cleaning
splits at gaps > 10 s by default):

============= ====== ============ ========================================
group         median p90          what flies
============= ====== ============ ========================================
calibration   5 s    5 s          navaid/ILS calibration (nice: 10 s)
gliders       9 s    24 s         sailplanes, irregular (FLARM-like gaps)
surveys       10 s   32 s         photo/lidar survey lines (some 20-31 s)
tv_relay      5 s    5 s          TV-relay aircraft (vasaloppet: 10 s)
firefighting  28 s   194 s        many CAL FIRE aircraft, sparse coverage
============= ====== ============ ========================================

None of these samples has an ``onground`` column, so calibration flights
keep their taxi and runway reports (altitude 0 ft); ``pixair_toulouse`` is
stored newest-first and is turned back into time order (nothing else is
reordered). ``data/README.md`` has the counts per group.
"""
from __future__ import annotations

import logging

import numpy as np
import pandas as pd

from . import geo, sources
from .schema import validate

log = logging.getLogger(__name__)

HELDOUT_SAMPLES = {
    "calibration": ("ajaccio", "bornholm", "brussels_ils", "brussels_vor", "cardiff", "funchal", "guatemala",
                    "kingston", "kiruna", "kota_kinabalu", "liege_sprimont", "lisbon", "london_gatwick",
                    "london_heathrow", "monastir", "montreal", "munich", "nice", "noumea", "perth", "sydney",
                    "toulouse", "vancouver", "vienna"),
    "gliders": ("alpi_italiane", "alto_adige", "cevennes", "danube_valley", "franconia", "luberon",
                "oxford_cambridge", "sisteron"),
    "surveys": ("georeal_fyn_island", "ign_fontainebleau", "ign_lot_et_garonne", "ign_mercantour", "indiana",
                "liguria", "mecsek_mountains", "pixair_toulouse", "texas"),
    "tv_relay": ("tour_de_france", "vasaloppet"),
    "firefighting": ("calfire",),
}
_USED = set(sources.EMS_SAMPLES) | set(sources.COLLECTIONS)
assert not _USED & {s for names in HELDOUT_SAMPLES.values() for s in names}, "held-out data overlaps adsb-real"


def heldout_names(groups=None) -> list[tuple[str, str]]:
    """``[(group, sample), ...]`` of ``groups`` (default: all), in :data:`HELDOUT_SAMPLES` order."""
    groups = list(HELDOUT_SAMPLES) if groups is None else [groups] if isinstance(groups, str) else list(groups)
    unknown = [g for g in groups if g not in HELDOUT_SAMPLES]
    if unknown:
        raise ValueError(f"unknown held-out group(s) {unknown}: choose from {list(HELDOUT_SAMPLES)}")
    return [(g, s) for g in groups for s in HELDOUT_SAMPLES[g]]


def _newest_first_to_time_order(df: pd.DataFrame) -> pd.DataFrame:
    """Reverse a flight stored newest-first (every step backwards); leave any other flight as it is."""
    ts = pd.to_datetime(df["timestamp"], utc=True)
    parts = []
    for fid, g in df.groupby("flight_id", sort=False):
        step = ts.loc[g.index].diff().dt.total_seconds().iloc[1:]
        if len(step) and (step <= 0).all() and (step < 0).any():
            log.info("%s is stored newest-first: reversed into time order", fid)
            g = g.iloc[::-1]
        parts.append(g)
    return pd.concat(parts)


def _airborne(df: pd.DataFrame, max_alt_m, max_gs_kt) -> pd.Series:
    keep = pd.Series(True, index=df.index)
    if "onground" in df:
        onground = df["onground"].astype(object)
        keep &= ~onground.where(onground.notna(), False).astype(bool)
    if max_alt_m is not None:
        keep &= (pd.to_numeric(df["altitude"], errors="coerce") * sources.FEET < max_alt_m).fillna(False)
    if max_gs_kt is not None and "groundspeed" in df:
        keep &= (pd.to_numeric(df["groundspeed"], errors="coerce") < max_gs_kt).fillna(False)
    return keep.astype(bool)


def heldout_real(groups=None, max_alt_m: float | None = None, max_gs_kt: float | None = None) -> pd.DataFrame:
    """Recorded ADS-B of the held-out ``traffic`` samples, raw, in the tidy schema.

    ``groups``: a key or keys of :data:`HELDOUT_SAMPLES` (default: all).
    Keeps airborne reports (``onground`` not true, where the column exists) and,
    when given, those below ``max_alt_m`` metres and ``max_gs_kt`` knots (the
    ``adsb-real`` filter is 1524 m, 160 kt). Otherwise nothing is removed:
    duplicates, spikes, gaps and missing values are left for
    :func:`rlstm_utils.data.cleaning.clean`. ``source`` is ``<group>/<sample>``;
    ``flight_id`` is ``<sample>-<icao24>`` (``<sample>-<flight_id>`` for calfire),
    ``t`` seconds since the flight's first report. Reads only the files
    installed with ``traffic``: no network.

    >>> df = heldout_real("tv_relay")
    >>> sorted(df.source.unique())
    ['tv_relay/tour_de_france', 'tv_relay/vasaloppet']
    """
    names = heldout_names(groups)
    frames = []
    for (group, sample), df in zip(names, sources._traffic_samples([s for _, s in names])):
        df = df[_airborne(df, max_alt_m, max_gs_kt)]
        if len(df):
            out = sources.from_traffic(_newest_first_to_time_order(df))
            frames.append(out.assign(source=f"{group}/{sample}"))
    if not frames:
        raise ValueError(f"no held-out reports left in {groups or list(HELDOUT_SAMPLES)} "
                         f"below {max_alt_m} m and {max_gs_kt} kt")
    return validate(pd.concat(frames, ignore_index=True))


# ---------------------------------------------------------------- synthetic geometry cases

PARIS = (48.8566, 2.3522)
SPEED_MS = 40.0


def _times(rng, duration, interval=(2.0, 3.0)):
    t, out = 0.0, []
    while t <= duration:
        out.append(t)
        t += rng.uniform(*interval)
    return np.array(out)


def _gnss(rng, t, sigma, tau=10.0):
    """Horizontal GNSS error, a first-order Gauss-Markov process (as in :mod:`rlstm_utils.data.simulate`)."""
    err = np.zeros((len(t), 2))
    e = rng.standard_normal(2) * sigma
    for k in range(len(t)):
        if k:
            phi = np.exp(-(t[k] - t[k - 1]) / tau)
            e = phi * e + np.sqrt(1 - phi ** 2) * sigma * rng.standard_normal(2)
        err[k] = e
    return err


def _straight(t, heading_deg, speed=SPEED_MS):
    """East/north of a straight line at ``speed`` through the origin at mid-time."""
    s = speed * (t - t[-1] / 2)
    h = np.radians(heading_deg)
    return s * np.sin(h), s * np.cos(h)


def _cases(rng):
    """``(case, centre lat, centre lon, t, east, north, alt)`` of every case; the ENU origin is the centre."""
    line = _times(rng, 300.0)
    e, n = _straight(line, 60.0)
    east = _times(rng, 0.2 * geo.metres_per_degree(PARIS[0])[1] / SPEED_MS)   # 0.2 deg of longitude
    ee, ne = _straight(east, 90.0)
    pole = _times(rng, 300.0)
    ep, np_ = _straight(pole, 0.0)                                               # due north through the centre
    turn = _times(rng, 240.0)
    rate = np.radians(3.0)                                                       # 3 deg/s: radius 764 m
    radius = SPEED_MS / rate
    climb = _times(rng, 250.0)
    ec, nc = _straight(climb, 135.0, speed=25.0)
    hover = _times(rng, 240.0)
    irregular = _times(rng, 400.0, (1.0, 8.0))
    ei, ni = _straight(irregular, 60.0)
    return [
        ("straight_paris", *PARIS, line, e, n, np.full(len(line), 120.0)),
        ("straight_antimeridian", PARIS[0], 180.0, east, ee, ne, np.full(len(east), 120.0)),
        ("straight_near_north_pole", 89.5, 0.0, line, e, n, np.full(len(line), 120.0)),
        ("straight_over_north_pole", 90.0, 0.0, pole, ep, np_, np.full(len(pole), 120.0)),
        ("straight_near_south_pole", -89.5, 0.0, line, e, n, np.full(len(line), 120.0)),
        ("straight_over_south_pole", -90.0, 0.0, pole, ep, np_, np.full(len(pole), 120.0)),
        ("turn_antimeridian", -17.0, 180.0, turn, radius * np.cos(rate * turn), radius * np.sin(rate * turn),
         np.full(len(turn), 300.0)),
        ("climb", 48.70, 2.10, climb, ec, nc, 150.0 + 4.0 * climb),
        ("hover", 48.80, 2.50, hover, np.zeros(len(hover)), np.zeros(len(hover)), np.full(len(hover), 50.0)),
        ("irregular_intervals", 48.90, 2.20, irregular, ei, ni, np.full(len(irregular), 120.0)),
    ]


def geometry_cases(seed: int = 0, gnss_sigma_m: float = 2.5, baro_sigma_m: float = 1.0) -> pd.DataFrame:
    """Synthetic trajectories with known truth that stress the geometry, deterministic in ``seed``.

    ``case`` (also in ``traj_id``/``flight_id`` as ``geo-<case>``):

    ========================== ================================================================
    straight_paris             40 m/s, heading 60 deg, 300 s, 120 m, near Paris
    straight_antimeridian      40 m/s due east at Paris' latitude, lon 179.9 -> -179.9
    straight_near_north_pole   the Paris line centred at 89.5 N (longitude sweeps ~10 deg)
    straight_over_north_pole   40 m/s straight over the North Pole (longitude jumps by 180 deg)
    straight_near_south_pole   the Paris line centred at 89.5 S
    straight_over_south_pole   straight over the South Pole
    turn_antimeridian          steady coordinated turn, 3 deg/s at 40 m/s (radius 764 m),
                               centred on the antimeridian at 17 S: crosses it twice a turn
    climb                      25 m/s heading 135 deg, climbing 4 m/s from 150 m
    hover                      stationary at 50 m: only noise moves
    irregular_intervals        the Paris line with report intervals uniform in 1-8 s
    ========================== ================================================================

    Report intervals are uniform in 2-3 s unless stated. A line is straight in
    the local East-North-Up plane at its centre, put on the ellipsoid with
    :func:`rlstm_utils.data.geo.enu_to_geodetic` (a great circle to within
    centimetres over these few km); altitude is the height profile itself.
    Reported positions add horizontal GNSS-like noise (Gauss-Markov,
    ``gnss_sigma_m`` per axis, 10 s correlation) and barometric noise
    (``baro_sigma_m``, white); ``lat_true``, ``lon_true``, ``alt_true`` are
    noise-free. ``source`` is ``geometry``.

    >>> df = geometry_cases()
    >>> bool((df.lon_true[df.case == "straight_antimeridian"] > 179.9).any()), df.case.nunique()
    (True, 10)
    """
    rng = np.random.default_rng(seed)
    frames = []
    for case, lat0, lon0, t, e, n, alt in _cases(rng):
        noise = _gnss(rng, t, gnss_sigma_m)
        lat_t, lon_t, _ = geo.enu_to_geodetic(e, n, 0.0, lat0, lon0, 0.0)
        lat, lon, _ = geo.enu_to_geodetic(e + noise[:, 0], n + noise[:, 1], 0.0, lat0, lon0, 0.0)
        lon, lon_t = (((v + 180.0) % 360.0) - 180.0 for v in (lon, lon_t))   # [-180, 180)
        tid = f"geo-{case}"
        frames.append(pd.DataFrame(dict(
            traj_id=tid, flight_id=tid, t=t, lat=lat, lon=lon, alt=alt + baro_sigma_m * rng.standard_normal(len(t)),
            source="geometry", case=case, lat_true=lat_t, lon_true=lon_t, alt_true=alt)))
    return validate(pd.concat(frames, ignore_index=True))


def summary(df: pd.DataFrame) -> pd.DataFrame:
    """Per ``source``: flights, reports, median/p90 report interval (s), median ground speed (m/s),
    median altitude (m) and the centre of the reports -- the numbers of ``data/README.md``."""
    dt = df.groupby("flight_id", sort=False).t.diff()
    rows = []
    for src, g in df.groupby("source", sort=False):
        gs = g["gs"] if "gs" in g else pd.Series(dtype=float)
        rows.append({"source": src, "flights": g.flight_id.nunique(), "reports": len(g),
                     "dt_median_s": dt.loc[g.index].median(), "dt_p90_s": dt.loc[g.index].quantile(0.9),
                     "gs_median_ms": gs.median(), "alt_median_m": g.alt.median(),
                     "lat": g.lat.median(), "lon": g.lon.median()})
    return pd.DataFrame(rows)


__all__ = ["HELDOUT_SAMPLES", "geometry_cases", "heldout_names", "heldout_real", "summary"]
