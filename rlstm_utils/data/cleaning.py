"""Cleaning: drop what cannot be used, and say so.

Every rule returns the rows it keeps and records what it removed in a
:class:`CleaningLog`: one row per dropped report (rule, trajectory, ``rows`` = 1,
detail, and the report's ``t``, ``lat``, ``lon``, ``alt``), and one row per split
trajectory for ``gap`` and ``segment``, which drop nothing (``rows`` counts the
splits or the points cut; no position). The rules, in the order :func:`clean`
applies them:

================ ==============================================================
rule             what it does
================ ==============================================================
missing          drop reports with a missing (NaN) t, lat, lon or alt
non_finite       drop reports with an infinite t, lat, lon or alt
out_of_range     drop reports with |lat| > 90, |lon| > 180, alt < -500 m or alt > 100 km
duplicate_time   drop a report whose time equals the previous report's
backwards_time   drop a report older than one already received
frozen_position  drop a report repeating the previous position exactly while the aircraft
                 reports a ground speed (``gs``) above ``hover_speed_ms``, sooner than its
                 arrival speed lets it stop (``max_decel_ms2``), or for longer than
                 ``max_hover_s``: a frozen feed, not a hover (a repeat otherwise is kept --
                 a hovering UAV, or positions quantised by the encoding; :func:`frozen`)
spike            drop a single report the track could not have reached
spoof            drop a displaced run of reports the track could not have reached
gap              split a trajectory where reports stop for > ``max_gap_s``
thin             keep every ``thin_every``-th report (never interpolate)
segment          cut trajectories longer than ``max_points`` into equal parts
too_short        drop trajectories with fewer than ``min_points`` points
================ ==============================================================

Rows keep the order they were received in; nothing is sorted or interpolated.

``spike`` and ``spoof`` come from one tracker (:func:`track_labels`): each
report joins the most established track (most reports) that could have
reached it from its last report (:func:`within_reach`, the test ``follow``'s
online tracks use too, :mod:`rlstm_utils.surveillance.tracks`), or starts a new
track. Each track's limit is ``follow``'s (:func:`speed_limit`): ``max_speed_ms``,
or ``SPEED_MARGIN`` x the track's own last speed or reported ground speed if faster
(a manned aircraft is not a spike); a receiver's feed also gets an allowance for
its quantisation and receive-time jitter, a table of exact positions none.
The largest track is the trajectory; every other track is
dropped (one report: ``spike``; more: ``spoof``) unless it is separated from
everything kept by a silence longer than ``max_gap_s`` *and* holds at least
``spoof_fraction`` of the largest track's reports -- then it is a genuine
restart and the gap rule makes it its own trajectory. So a displaced segment,
however long, that returns to the track or never connects is dropped, at the
start of a trajectory too, and a short far-away segment after a silence is
never adopted as the new truth.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pandas as pd

from . import geo

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CleaningConfig:
    max_speed_ms: float = 150.0   # horizontal speed above which a jump is impossible
    max_vrate_ms: float = 40.0    # vertical rate above which a jump is impossible
    max_gap_s: float = 10.0       # longer silences split a trajectory
    thin_every: int = 1           # keep every n-th report (2: 1 s -> 2 s)
    max_points: int = 120         # longer trajectories are cut into equal parts
    min_points: int = 21          # paper: training trajectories have > 20 points
    spoof_fraction: float = 0.5   # an unreachable restart after a gap is kept only if this large
    hover_speed_ms: float = 2.0   # a position repeated while the aircraft reports a faster ground speed is frozen
    max_hover_s: float = 600.0    # ... as is one held unchanged longer than this (no hover lasts so long exactly)
    max_decel_ms2: float = 10.0   # ... or sooner than its speed on arriving there lets it stop (1 g)

    def __post_init__(self):
        if not self.hover_speed_ms >= 0 or not self.max_hover_s > 0 or not self.max_decel_ms2 > 0:
            raise ValueError(f"hover_speed_ms must be >= 0, max_hover_s and max_decel_ms2 > 0, not "
                             f"{self.hover_speed_ms}, {self.max_hover_s} and {self.max_decel_ms2}")


WHERE = ["t", "lat", "lon", "alt"]                       # where and when a dropped report was
COLUMNS = ["rule", "traj_id", "rows", "detail", *WHERE]


class CleaningLog:
    """What each rule removed -- each dropped report, where and when it was -- and the totals after each rule."""

    def __init__(self):
        self.parts: list[pd.DataFrame] = []
        self.stages: list[dict] = []

    def record(self, rule, traj_id, n_rows, detail=""):
        """A rule that split ``traj_id`` (``gap``, ``segment``): one row, no position."""
        if n_rows:
            self.parts.append(pd.DataFrame([{"rule": rule, "traj_id": traj_id, "rows": int(n_rows),
                                             "detail": detail}]))
            log.debug("%s: %s -> %d rows %s", rule, traj_id, n_rows, detail)

    def dropped(self, rule, rows: pd.DataFrame, detail=""):
        """The reports ``rows`` dropped by ``rule``: one row each, grouped by trajectory in the order the
        trajectories first appear, each trajectory's reports in the order they were received."""
        if len(rows):
            first = pd.unique(rows.traj_id)
            order = np.argsort(pd.Categorical(rows.traj_id, categories=first).codes, kind="stable")
            part = rows.iloc[order][["traj_id", *WHERE]].astype({c: float for c in WHERE})
            self.parts.append(part.assign(rule=rule, rows=1, detail=detail).reset_index(drop=True))
            log.debug("%s: %d rows in %d trajectories %s", rule, len(rows), len(first), detail)

    def stage(self, rule, df):
        self.stages.append({"rule": rule, "trajectories": int(df.traj_id.nunique()),
                                "points": len(df)})

    @property
    def table(self) -> pd.DataFrame:
        """One row per dropped report (with its ``t``, ``lat``, ``lon``, ``alt``) and per (split rule,
        trajectory); ``table.groupby("rule").rows.sum()`` counts what each rule did."""
        if not self.parts:
            return pd.DataFrame(columns=COLUMNS)
        return pd.concat(self.parts, ignore_index=True).reindex(columns=COLUMNS)

    @property
    def summary(self) -> pd.DataFrame:
        """Trajectories and points remaining after each rule."""
        return pd.DataFrame(self.stages, columns=["rule", "trajectories", "points"])


def _drop(df, mask, rule, clog, detail=""):
    """Drop rows where ``mask`` is true, logging each one."""
    clog.dropped(rule, df.loc[mask], detail)
    return df.loc[~mask]


def _per_traj(df):
    return df.groupby("traj_id", sort=False, group_keys=False)


def drop_missing(df, clog):
    mask = df[["t", "lat", "lon", "alt"]].isna().any(axis=1)
    return _drop(df, mask, "missing", clog, "NaN in t/lat/lon/alt")


def drop_non_finite(df, clog):
    """+/-inf would become NaN in East-North-Up, where every comparison is false."""
    mask = np.isinf(df[["t", "lat", "lon", "alt"]].to_numpy(float)).any(axis=1)
    return _drop(df, pd.Series(mask, index=df.index), "non_finite", clog, "inf in t/lat/lon/alt")


MAX_ALT_M = 100_000.0   # the Karman line: no ADS-B report comes from higher up


def drop_out_of_range(df, clog):
    mask = (df.lat.abs() > 90) | (df.lon.abs() > 180) | (df.alt < -500) | (df.alt > MAX_ALT_M)
    return _drop(df, mask, "out_of_range", clog, "|lat|>90, |lon|>180, alt<-500 m or alt>100 km")


def drop_bad_time(df, clog):
    """Duplicate and backwards timestamps, judged against what was received before."""
    prev_max = _per_traj(df)["t"].transform(lambda t: t.cummax().shift())
    df = _drop(df, df.t == prev_max, "duplicate_time", clog, "same t as an earlier report")
    prev_max = _per_traj(df)["t"].transform(lambda t: t.cummax().shift())
    return _drop(df, df.t < prev_max, "backwards_time", clog, "t earlier than a received report")


def frozen(held_s, reported_speed, cfg: CleaningConfig, arrival_speed=np.nan):
    """Whether a report repeating its track's position, held unchanged for ``held_s`` seconds, is a frozen feed
    rather than a hover: the aircraft reports a ground speed above ``hover_speed_ms``, or it arrived at the
    position faster (``arrival_speed``, the step that brought it there) than it could have stopped in
    ``held_s`` at ``max_decel_ms2`` (an airliner holding a position 10 s), or the repeat has lasted longer
    than ``max_hover_s``; NaN: no speed known. The one rule of :func:`drop_frozen` and of ``follow``'s online
    tracks (:mod:`rlstm_utils.surveillance.tracks`)."""
    held = np.asarray(held_s, float)
    speed = np.nan_to_num(np.asarray(reported_speed, float), nan=0.0)
    arrival = np.nan_to_num(np.asarray(arrival_speed, float), nan=0.0)
    return ((speed > cfg.hover_speed_ms) | (arrival > cfg.hover_speed_ms + cfg.max_decel_ms2 * held)
            | (held > cfg.max_hover_s))


def drop_frozen(df, clog, cfg: CleaningConfig):
    """Reports repeating the previous position exactly are kept (a hover is a track), unless :func:`frozen`."""
    g = _per_traj(df)
    same = pd.Series(True, index=df.index)
    for c in ("lat", "lon", "alt"):
        same &= g[c].diff().eq(0)
    run = (~same).astype(int).groupby(df.traj_id, sort=False).cumsum()       # one number per held position
    step = geo.haversine_m(df.lat, df.lon, g.lat.shift(), g.lon.shift()) / g.t.diff()
    held_at = df.assign(step=step).groupby([df.traj_id, run], sort=False)    # one group per held position
    held = df.t - held_at.t.transform("first")
    arrival = held_at.step.transform("first")                                # the step that arrived there
    speed = df.gs if "gs" in df else np.nan
    mask = same & pd.Series(frozen(held, speed, cfg, arrival), index=df.index)
    return _drop(df, mask, "frozen_position", clog,
                 f"position repeated while reporting > {cfg.hover_speed_ms:g} m/s, sooner than the aircraft could "
                 f"stop, or for > {cfg.max_hover_s:g} s")


POSITION_QUANTUM_M = 3.0     # two positions rounded to 5 decimals (SBS) can be this far apart for nothing
ALTITUDE_QUANTUM_M = 7.62    # altitudes come in 25 ft steps
TIME_JITTER_S = 0.3          # receive-time jitter on the interval between two reports
SPEED_MARGIN = 1.5           # a track may go this much faster than its own recent speed
FASTEST_MS = 350.0           # the own speed counted at most (airliners with a tail wind), so one bad step
                             # can widen a track's limit to 525 m/s, not without bound


def speed_limit(cfg: CleaningConfig, own_speed: float = 0.0) -> float:
    """A live track's horizontal speed limit: ``max_speed_ms``, or ``SPEED_MARGIN`` x its own speed (at most
    ``FASTEST_MS``) if faster."""
    own = own_speed if own_speed == own_speed else 0.0          # NaN: no speed known
    return max(cfg.max_speed_ms, SPEED_MARGIN * min(own, FASTEST_MS))


def within_reach(dist_h, dz, dt, max_speed, max_vrate, quantised: bool = False):
    """Whether a report ``dist_h`` metres away (``dz`` up) could have been reached in ``dt`` seconds at
    ``max_speed`` / ``max_vrate``. ``quantised``: the reports come from a receiver's feed (SBS text), so allow
    for its quantisation (positions to 5 decimals, 25 ft altitude steps) and receive-time jitter; a table of
    exact positions and times (the datasets, a user's file) gets none. NaN: no."""
    q_h, q_v, jitter = (POSITION_QUANTUM_M, ALTITUDE_QUANTUM_M, TIME_JITTER_S) if quantised else (0.0, 0.0, 0.0)
    span = dt + jitter
    return (dt > 0) & (dist_h - q_h <= max_speed * span) & (abs(dz) - q_v <= max_vrate * span)


def _reachable(e, n, u, t, last, limit, i, cfg):
    """Which tracks (their last reports ``last``, their speed limits ``limit``) could have reached report ``i``:
    exact positions and times (a table, not a receiver's feed)."""
    return within_reach(np.hypot(e[i] - e[last], n[i] - n[last]), u[i] - u[last], t[i] - t[last],
                        limit, cfg.max_vrate_ms)


def track_labels(e, n, u, t, cfg: CleaningConfig, gs=None) -> np.ndarray:
    """Track number of every report (see the module docstring); track 0 is the first one started. Each track's
    speed limit is ``follow``'s (:func:`speed_limit`): ``max_speed_ms``, or faster after the track's own last
    step or the ground speed ``gs`` reported with it (NaN or None: none reported)."""
    gs = np.full(len(t), np.nan) if gs is None else np.asarray(gs, float)
    labels = np.zeros(len(t), int)
    last, size, own = [0], [1], [0.0]      # per track: its last report, its number of reports, its last speed
    limit = [speed_limit(cfg, np.nan_to_num(gs[0]))]
    for i in range(1, len(t)):
        big = int(np.argmax(size))
        if _reachable(e, n, u, t, np.array([last[big]]), limit[big], i, cfg)[0]:
            k = big                           # the usual case: the established track goes on
        else:
            ok = np.flatnonzero(_reachable(e, n, u, t, np.array(last), np.array(limit), i, cfg))
            k = int(ok[np.argmax(np.array(size)[ok])]) if len(ok) else len(last)
        if k == len(last):
            last.append(i)
            size.append(0)
            own.append(0.0)
            limit.append(0.0)
        else:
            j = last[k]
            own[k] = float(np.hypot(e[i] - e[j], n[i] - n[j]) / (t[i] - t[j]))
        limit[k] = speed_limit(cfg, max(own[k], np.nan_to_num(gs[i])))
        labels[i], last[k], size[k] = k, i, size[k] + 1
    return labels


def _kept_tracks(labels, t, cfg):
    """Tracks to keep: the largest, and any large one cut off from them by silences."""
    sizes = np.bincount(labels)
    order = np.argsort(-sizes, kind="stable")
    keep, kept_t = [order[0]], t[labels == order[0]]
    for k in order[1:]:
        tk = t[labels == k]
        apart = not ((kept_t >= tk.min() - cfg.max_gap_s) & (kept_t <= tk.max() + cfg.max_gap_s)).any()
        if apart and sizes[k] >= cfg.spoof_fraction * sizes[order[0]]:
            keep.append(k)
            kept_t = np.concatenate([kept_t, tk])
    return keep


def _displaced(g, cfg):
    """Per report of one trajectory: '' (kept), 'spike' or 'spoof'."""
    e, n, u = geo.geodetic_to_enu(g.lat.to_numpy(), g.lon.to_numpy(), g.alt.to_numpy(),
                                  g.lat.iloc[0], g.lon.iloc[0], 0.0)
    t = g.t.to_numpy(float)
    labels = track_labels(e, n, u, t, cfg, g.gs.to_numpy(float) if "gs" in g else None)
    sizes = np.bincount(labels)
    verdict = np.where(sizes[labels] == 1, "spike", "spoof")
    verdict[np.isin(labels, _kept_tracks(labels, t, cfg))] = ""
    return pd.Series(verdict, index=g.index)


def drop_spikes(df, clog, cfg):
    """Drop the reports no established track could have reached (rules ``spike`` and ``spoof``)."""
    parts = [_displaced(g, cfg) for _, g in _per_traj(df)]
    verdict = pd.concat(parts).reindex(df.index) if parts else pd.Series("", index=df.index)
    limits = (f"speed > {cfg.max_speed_ms:g} m/s (or {SPEED_MARGIN:g} x the track's own or reported speed) or "
              f"vertical rate > {cfg.max_vrate_ms:g} m/s")
    df = _drop(df, verdict == "spike", "spike", clog, f"one report unreachable: {limits}")
    return _drop(df, verdict.reindex(df.index) == "spoof", "spoof", clog,
                 f"displaced run of reports, unreachable from the track: {limits}")


def split_gaps(df, clog, cfg):
    gap = _per_traj(df)["t"].diff() > cfg.max_gap_s
    part = gap.astype(int).groupby(df.traj_id, sort=False).cumsum()
    for tid, n in part.groupby(df.traj_id, sort=False).max().items():
        clog.record("gap", tid, n, f"split into {n + 1} parts at gaps > {cfg.max_gap_s:g} s")
    out = df.copy()
    out["traj_id"] = out.traj_id + "#" + part.astype(str)
    return out


def thin(df, clog, cfg):
    if cfg.thin_every <= 1:
        return df
    keep = _per_traj(df).cumcount() % cfg.thin_every == 0
    return _drop(df, ~keep, "thin", clog, f"kept every {cfg.thin_every} reports")


def segment(df, clog, cfg):
    pieces = []
    for tid, g in _per_traj(df):
        n_parts = int(np.ceil(len(g) / cfg.max_points))
        labels = np.concatenate([np.full(len(c), k) for k, c in
                                 enumerate(np.array_split(np.arange(len(g)), n_parts))])
        if n_parts > 1:
            clog.record("segment", tid, len(g), f"cut into {n_parts} parts of <= {cfg.max_points}")
        pieces.append(g.assign(traj_id=g.traj_id + ":" + pd.Series(labels, index=g.index).astype(str)))
    return pd.concat(pieces) if pieces else df


def drop_short(df, clog, cfg):
    size = _per_traj(df)["t"].transform("size")
    return _drop(df, size < cfg.min_points, "too_short", clog, f"fewer than {cfg.min_points} points")


def _rename(df):
    """Readable final ids: ``<flight_id>-<k>``, k counting pieces in time order."""
    order = df.drop_duplicates("traj_id")[["traj_id", "flight_id"]]
    order = order.assign(k=order.groupby("flight_id").cumcount())
    names = dict(zip(order.traj_id, order.flight_id + "-" + order.k.astype(str).str.zfill(2)))
    return df.assign(traj_id=df.traj_id.map(names))


def clean(df: pd.DataFrame, config: CleaningConfig | None = None):
    """Apply every rule in order. Returns ``(clean_df, log)``; ``df`` is not modified.

    >>> raw = pd.DataFrame(dict(traj_id="a", flight_id="a", t=[0., 2., 2., 4.],
    ...                         lat=[47.0, 47.0001, 47.0002, 47.0003], lon=8.0, alt=500.0))
    >>> out, clog = clean(raw, CleaningConfig(min_points=2))
    >>> len(out), clog.table.rule.tolist()
    (3, ['duplicate_time'])
    """
    cfg = config or CleaningConfig()
    clog = CleaningLog()
    out = df.copy()
    clog.stage("input", out)
    for rule, fn in [("missing", drop_missing), ("non_finite", drop_non_finite),
                     ("out_of_range", drop_out_of_range),
                     ("duplicate/backwards_time", drop_bad_time)]:
        out = fn(out, clog)
        clog.stage(rule, out)
    for rule, fn in [("frozen_position", drop_frozen), ("spike/spoof", drop_spikes), ("gap", split_gaps),
                     ("thin", thin), ("segment", segment), ("too_short", drop_short)]:
        out = fn(out, clog, cfg)
        clog.stage(rule, out)
    out = _rename(out).reset_index(drop=True)
    return out, clog


__all__ = ["CleaningConfig", "CleaningLog", "clean", "frozen"]
