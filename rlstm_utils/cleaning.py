"""Cleaning: drop what cannot be used, and say so.

Every rule returns the rows it keeps and records what it removed in a
:class:`CleaningLog` (rule, trajectory, rows affected, detail). The rules, in
the order :func:`clean` applies them:

================ ==============================================================
rule             what it does
================ ==============================================================
missing          drop reports with a missing t, lat, lon or alt
out_of_range     drop reports with |lat| > 90, |lon| > 180 or alt < -500 m
duplicate_time   drop a report whose time equals the previous report's
backwards_time   drop a report older than one already received
stale_position   drop a report repeating the previous position exactly
spike            drop a report implying an impossible speed or vertical rate
gap              split a trajectory where reports stop for > ``max_gap_s``
thin             keep every ``thin_every``-th report (never interpolate)
segment          cut trajectories longer than ``max_points`` into equal parts
too_short        drop trajectories with fewer than ``min_points`` points
================ ==============================================================

Rows keep the order they were received in; nothing is sorted or interpolated.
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


class CleaningLog:
    """What each rule removed, per trajectory, and the totals after each rule."""

    def __init__(self):
        self.rows: list[dict] = []
        self.stages: list[dict] = []

    def record(self, rule, traj_id, n_rows, detail=""):
        if n_rows:
            self.rows.append(dict(rule=rule, traj_id=traj_id, rows=int(n_rows), detail=detail))
            log.info("%s: %s -> %d rows %s", rule, traj_id, n_rows, detail)

    def stage(self, rule, df):
        self.stages.append(dict(rule=rule, trajectories=int(df.traj_id.nunique()),
                                points=int(len(df))))

    @property
    def table(self) -> pd.DataFrame:
        """One row per (rule, trajectory) that lost rows."""
        return pd.DataFrame(self.rows, columns=["rule", "traj_id", "rows", "detail"])

    @property
    def summary(self) -> pd.DataFrame:
        """Trajectories and points remaining after each rule."""
        return pd.DataFrame(self.stages, columns=["rule", "trajectories", "points"])


def _drop(df, mask, rule, clog, detail=""):
    """Drop rows where ``mask`` is true, logging the count per trajectory."""
    for tid, n in df.loc[mask, "traj_id"].value_counts(sort=False).items():
        clog.record(rule, tid, n, detail)
    return df.loc[~mask]


def _per_traj(df):
    return df.groupby("traj_id", sort=False, group_keys=False)


def drop_missing(df, clog):
    mask = df[["t", "lat", "lon", "alt"]].isna().any(axis=1)
    return _drop(df, mask, "missing", clog, "NaN in t/lat/lon/alt")


def drop_out_of_range(df, clog):
    mask = (df.lat.abs() > 90) | (df.lon.abs() > 180) | (df.alt < -500)
    return _drop(df, mask, "out_of_range", clog, "|lat|>90, |lon|>180 or alt<-500 m")


def drop_bad_time(df, clog):
    """Duplicate and backwards timestamps, judged against what was received before."""
    prev_max = _per_traj(df)["t"].transform(lambda t: t.cummax().shift())
    df = _drop(df, df.t == prev_max, "duplicate_time", clog, "same t as an earlier report")
    prev_max = _per_traj(df)["t"].transform(lambda t: t.cummax().shift())
    return _drop(df, df.t < prev_max, "backwards_time", clog, "t earlier than a received report")


def drop_stale(df, clog):
    same = pd.Series(True, index=df.index)
    for c in ("lat", "lon", "alt"):
        same &= _per_traj(df)[c].diff().eq(0)
    return _drop(df, same, "stale_position", clog, "position repeated unchanged")


def _spike_mask(g, cfg):
    e, n, u = geo.geodetic_to_enu(g.lat.to_numpy(), g.lon.to_numpy(), g.alt.to_numpy(),
                                  g.lat.iloc[0], g.lon.iloc[0], 0.0)
    t = g.t.to_numpy()
    bad = np.zeros(len(g), bool)
    k = 0  # last kept point
    for i in range(1, len(g)):
        dt = t[i] - t[k]
        if dt > cfg.max_gap_s:  # after a silence, start afresh (the gap rule splits here)
            k = i
            continue
        speed = np.hypot(e[i] - e[k], n[i] - n[k]) / dt
        vrate = abs(u[i] - u[k]) / dt
        if speed > cfg.max_speed_ms or vrate > cfg.max_vrate_ms:
            bad[i] = True
        else:
            k = i
    return pd.Series(bad, index=g.index)


def drop_spikes(df, clog, cfg):
    parts = [_spike_mask(g, cfg) for _, g in _per_traj(df)]
    mask = pd.concat(parts).reindex(df.index) if parts else pd.Series(False, index=df.index)
    return _drop(df, mask, "spike", clog,
                 f"speed > {cfg.max_speed_ms:g} m/s or vertical rate > {cfg.max_vrate_ms:g} m/s")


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
    order["k"] = order.groupby("flight_id").cumcount()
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
    for rule, fn in [("missing", drop_missing), ("out_of_range", drop_out_of_range),
                     ("duplicate/backwards_time", drop_bad_time), ("stale_position", drop_stale)]:
        out = fn(out, clog)
        clog.stage(rule, out)
    for rule, fn in [("spike", drop_spikes), ("gap", split_gaps), ("thin", thin),
                     ("segment", segment), ("too_short", drop_short)]:
        out = fn(out, clog, cfg)
        clog.stage(rule, out)
    out = _rename(out).reset_index(drop=True)
    return out, clog


__all__ = ["CleaningConfig", "CleaningLog", "clean"]
