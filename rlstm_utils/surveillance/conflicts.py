"""Conflict detection: closest-approach geometry over all pairs, and the alert book.

Geometry (after BlueSky's ``asas/statebased.py`` ``detect``, generalised from
one straight line per aircraft to a piecewise-linear predicted path): on each
segment between common look-ahead times the relative motion of a pair is
linear, so the times at which the horizontal distance is below ``R`` and the
vertical distance below ``V`` are intervals found in closed form. A pair is in
conflict when both intervals overlap somewhere within the look-ahead. ``R`` and
``V`` are the separation minima inflated by both UAVs' error radii at that
look-ahead: the split-conformal quantile (:func:`calibrate_radius`) of the
predictor's errors on training data, so an alert means "loss of separation
possible at the stated level".

:class:`AlertBook` turns conflicts into one alert per pair per encounter:
``new`` when it first appears, ``update`` (at most every ``update_s``) while
it lasts, ``closed`` after ``close_after_s`` without conflict (or when a track
expires). Each is one JSON line.
"""
from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np

from ..core.settings import check, setting
from ..core.validate import Rule


def calibrate_radius(errors_by_horizon: np.ndarray, level: float = 0.9) -> np.ndarray:
    """Split-conformal radius per horizon: the ceil((n+1) level)-th smallest of n errors.

    ``errors_by_horizon`` (n, H), NaN where a horizon has no target. With too few
    errors for the level the radius is infinite (no finite guarantee).

    >>> calibrate_radius(np.arange(1.0, 11.0)[:, None], 0.8).tolist()
    [9.0]
    """
    E = np.asarray(errors_by_horizon, float)
    E = E[:, None] if E.ndim == 1 else E
    out = np.full(E.shape[1], np.inf)
    for h in range(E.shape[1]):
        e = np.sort(E[np.isfinite(E[:, h]), h])
        k = math.ceil((len(e) + 1) * level)
        if 1 <= k <= len(e):
            out[h] = e[k - 1]
    return out


@dataclass(frozen=True)
class Radius:
    """Error radii (m) at ``lags`` seconds after a track's last report; 0 at lag 0, held beyond."""
    lags: tuple
    horizontal: tuple
    vertical: tuple
    level: float = 0.9
    predictor: str = ""

    def at(self, lag) -> tuple[np.ndarray, np.ndarray]:
        xp = np.concatenate([[0.0], self.lags])
        return (np.interp(lag, xp, np.concatenate([[0.0], self.horizontal])),
                np.interp(lag, xp, np.concatenate([[0.0], self.vertical])))

    def to_dict(self) -> dict:
        return {"lags": list(self.lags), "horizontal": list(self.horizontal), "vertical": list(self.vertical),
                    "level": self.level, "predictor": self.predictor}

    @classmethod
    def from_dict(cls, d: dict) -> Radius:
        """The radius :meth:`to_dict` wrote (other keys are ignored)."""
        return cls(tuple(d["lags"]), tuple(d["horizontal"]), tuple(d["vertical"]), d["level"], d["predictor"])

    @classmethod
    def zero(cls) -> Radius:
        return cls(lags=(1.0,), horizontal=(0.0,), vertical=(0.0,), level=0.0)


def path_at(tau_f: np.ndarray, pred: np.ndarray, last: np.ndarray, lag: np.ndarray) -> np.ndarray:
    """Positions (N, S, 3) at ``lag`` (N, S) seconds after each last report, on the piecewise-linear
    path through ``last`` (N, 3) at lag 0 and ``pred`` (N, H, 3) at ``tau_f`` (N, H); the last
    segment is extended beyond the furthest horizon."""
    order = np.argsort(tau_f, axis=1)
    knots = np.concatenate([np.zeros((len(tau_f), 1)), np.take_along_axis(tau_f, order, 1)], 1)
    pts = np.concatenate([last[:, None], np.take_along_axis(pred, order[..., None], 1)], 1)
    k = np.clip((knots[:, None, :] <= lag[..., None]).sum(-1) - 1, 0, knots.shape[1] - 2)   # (N, S)
    t0, t1 = np.take_along_axis(knots, k, 1), np.take_along_axis(knots, k + 1, 1)
    w = ((lag - t0) / np.maximum(t1 - t0, 1e-9))[..., None]
    p0 = np.take_along_axis(pts, k[..., None], 1)
    p1 = np.take_along_axis(pts, k[..., None] + 1, 1)
    return p0 + w * (p1 - p0)


def relative(pos: np.ndarray, pairs: np.ndarray, grid=None, frame=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each pair's first track relative to its second on paths ``pos`` (N, S, 3): east, north and up arrays
    (P, S). With ``grid`` (a :class:`.tracks.Grid` with an origin, the plane ``pos`` is on) east and north are
    measured in the frame local to the pair's midpoint at each time (:meth:`.tracks.Grid.local`), so the pair
    geometry is exact however far the pair is from the plane's origin; without it, on the plane as given.
    The map at the midpoint is taken as the mean of the two tracks' maps (:meth:`.tracks.Grid.jacobian`,
    one per track and time, not per pair: ten times fewer trigonometric functions on a dense airspace),
    equal to it within (separation / Earth radius)^2: a micrometre at 1 km. ``frame``: those maps of every
    track of ``pos`` (``grid.jacobian`` of its x and y), computed once for many calls."""
    a, b = pairs[:, 0], pairs[:, 1]
    dx, dy, dz = (pos[a, :, c] - pos[b, :, c] for c in range(3))
    if grid is None or grid.origin is None or not len(pairs):
        return dx, dy, dz
    if frame is None:
        tracks, ab = np.unique(pairs, return_inverse=True)      # the maps of the tracks in a pair only
        frame = grid.jacobian(pos[tracks, :, 0], pos[tracks, :, 1])
        a, b = ab.reshape(pairs.shape).T
    shear, scale = frame
    return dx - 0.5 * (shear[a] + shear[b]) * dy, 0.5 * (scale[a] + scale[b]) * dy, dz


def candidate_pairs(xy: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """Pairs (P, 2), i < j, whose current horizontal distance is below ``reach_i + reach_j``, in (i, j) order."""
    parts = list(candidate_chunks(xy, reach, chunk=max(len(xy), 1) ** 2))
    pairs = np.concatenate(parts) if parts else np.zeros((0, 2), int)
    return pairs[pair_order(pairs)]


def pair_order(pairs: np.ndarray) -> np.ndarray:
    """The permutation that puts ``pairs`` (P, 2) in (i, j) order, however they were found."""
    return np.lexsort((pairs[:, 1], pairs[:, 0]))


def reach_classes(reach: np.ndarray, least: int = 256) -> list[np.ndarray]:
    """The tracks (indices, ascending) grouped by reach within a factor of 2, a group of fewer than ``least``
    tracks joined to the next wider (the widest stay apart, however few): the search radius of a group pair is
    the sum of their largest reaches, so a few tracks of a wide reach do not widen the search of all others, and
    a few tracks make one group, one search."""
    ok = ~np.isnan(reach)                      # a reach of NaN (no path) reaches no one
    if not ok.any():
        return []
    ratio = reach / reach[ok].min()
    k = np.where(np.isfinite(ratio), np.floor(np.log2(np.maximum(ratio, 1.0))), 2048).astype(int)
    classes, counts = np.unique(k[ok], return_counts=True)
    groups, since = [], 0
    for c, total in zip(classes, np.cumsum(counts)):
        if total - since >= least or c == classes[-1]:
            groups.append((c, total - since))
            since = total
    bounds = np.array([c for c, _ in groups])
    g = np.searchsorted(bounds, k)                       # the group of each track: its class or the next wider
    return [np.flatnonzero(ok & (g == i)) for i in range(len(bounds))]


def candidate_chunks(xy: np.ndarray, reach: np.ndarray, chunk: int):
    """:func:`candidate_pairs` as arrays (each pair once, i < j) of about ``chunk`` pairs at most, found in a
    working set bounded by it: per pair of reach classes (:func:`reach_classes`) the neighbours within the sum
    of the two classes' largest reaches are counted first (no list is built), then found a block of tracks at a
    time (one block: sparse traffic), each kept where its distance is below the pair's own reach; the classes'
    pairs are joined up to ``chunk`` (sparse traffic: one array)."""
    held, n = [], 0
    for part in _class_pairs(xy, reach, chunk):
        if n + len(part) > chunk and held:
            yield np.concatenate(held)
            held, n = [], 0
        held.append(part)
        n += len(part)
    yield np.concatenate(held) if held else np.zeros((0, 2), int)


def _class_pairs(xy, reach, chunk):
    if len(xy) < 2:
        return
    from scipy.spatial import cKDTree  # here: ~0.3 s to import, and a router or a consumer never needs it

    groups = reach_classes(np.asarray(reach, float))
    trees = [cKDTree(xy[g]) for g in groups]
    top = [float(reach[g].max()) for g in groups]
    for u, (gu, tu) in enumerate(zip(groups, trees)):
        for v in range(u, len(groups)):
            r, gv, tv = top[u] + top[v], groups[v], trees[v]
            counts = tv.query_ball_point(xy[gu], r, return_length=True)
            if counts.sum() <= chunk:
                yield _found(xy, reach, tu, tv, gu, gv, r, u == v)
                continue
            for block in _blocks(counts, chunk):
                yield _found(xy, reach, cKDTree(xy[gu[block]]), tv, gu[block], gv, r, u == v)


def _blocks(counts: np.ndarray, chunk: int):
    """Consecutive slices of ``counts`` whose sums stay within ``chunk`` (a single count above it: its own)."""
    end = np.cumsum(counts)
    lo = 0
    while lo < len(counts):
        hi = max(int(np.searchsorted(end, end[lo] - counts[lo] + chunk, "right")), lo + 1)
        yield slice(lo, hi)
        lo = hi


def _found(xy, reach, ta, tb, ga, gb, r, same):
    """Pairs between the tracks ``ga`` of tree ``ta`` and ``gb`` of ``tb`` within ``r``, as (i < j) of the
    whole set, each once, within their own reach."""
    if same and ta is tb:                      # one group with itself: each pair once, (i < j) as ga ascends
        m = ta.query_pairs(r, output_type="ndarray")
        i, j = ga[m[:, 0]], ga[m[:, 1]]
    else:
        m = ta.sparse_distance_matrix(tb, r, output_type="ndarray")
        i, j = ga[m["i"]], gb[m["j"]]
    if same:                                   # a block against its group: both orders and itself come back
        keep = i < j
        i, j = i[keep], j[keep]
    i, j = np.minimum(i, j), np.maximum(i, j)
    d = np.hypot(*(xy[i] - xy[j]).T)
    keep = d < reach[i] + reach[j]
    return np.stack([i[keep], j[keep]], 1)


def _interval_h(dx, dy, ddx, ddy, R):
    """u in [0, 1] where |(dx, dy) + u (ddx, ddy)| < R, per element: (lo, hi), empty when lo >= hi."""
    a = ddx * ddx + ddy * ddy
    b = 2 * (dx * ddx + dy * ddy)
    c = (dx * dx + dy * dy) - R * R
    disc = b * b - 4 * a * c
    still = a < 1e-12
    root = np.sqrt(np.maximum(disc, 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        lo = np.where(still, np.where(c < 0, 0.0, 1.0), (-b - root) / (2 * a))
        hi = np.where(still, np.where(c < 0, 1.0, 0.0), (-b + root) / (2 * a))
    empty = ~still & (disc < 0)
    return np.where(empty, 1.0, lo), np.where(empty, 0.0, hi)


def _interval_v(z0, dz, V):
    with np.errstate(divide="ignore", invalid="ignore"):
        u1, u2 = (-V - z0) / dz, (V - z0) / dz
    still = np.abs(dz) < 1e-9
    lo = np.where(still, np.where(np.abs(z0) < V, 0.0, 1.0), np.minimum(u1, u2))
    hi = np.where(still, np.where(np.abs(z0) < V, 1.0, 0.0), np.maximum(u1, u2))
    return lo, hi


def detect(pos: np.ndarray, s: np.ndarray, rh: np.ndarray, rv: np.ndarray, pairs: np.ndarray,
           min_h: float = 50.0, min_v: float = 15.0, grid=None, frame=None) -> dict[str, np.ndarray]:
    """Conflicts of ``pairs`` (P, 2) on paths ``pos`` (N, S, 3) (x, y, z metres) at common times
    ``s`` (S,) seconds from now, with error radii ``rh``, ``rv`` (N, S).

    Returns arrays (P,): ``conflict``; ``t_in`` (first time both inflated minima are
    infringed, s, NaN if never); ``t_cpa``, ``h_cpa`` (closest horizontal approach of
    the predicted centres within the look-ahead, its time and distance) and
    ``v_cpa`` (vertical distance then). With ``grid`` the pairs' geometry is measured in each pair's local
    frame (:func:`relative`; ``frame``: its maps, precomputed).
    """
    a, b = pairs[:, 0], pairs[:, 1]
    # one (P, S-1) array per coordinate: the relative position at each segment's start and its change
    # (arithmetic on whole arrays, no reductions over an axis of length 2 or 3)
    (x0, dx), (y0, dy), (z0, dz) = ((d[:, :-1], d[:, 1:] - d[:, :-1]) for d in relative(pos, pairs, grid, frame))
    R = min_h + np.maximum(rh[a, :-1], rh[a, 1:]) + np.maximum(rh[b, :-1], rh[b, 1:])
    V = min_v + np.maximum(rv[a, :-1], rv[a, 1:]) + np.maximum(rv[b, :-1], rv[b, 1:])
    hlo, hhi = _interval_h(x0, y0, dx, dy, R)
    vlo, vhi = _interval_v(z0, dz, V)
    lo = np.maximum(np.maximum(hlo, vlo), 0.0)
    hi = np.minimum(np.minimum(hhi, vhi), 1.0)
    hit = lo < hi                                                # (P, S-1)
    seg_t = s[:-1] + lo * np.diff(s)
    conflict = hit.any(1)
    first = np.argmax(hit, 1)
    rows = np.arange(len(pairs))
    t_in = np.where(conflict, seg_t[rows, first], np.nan)
    # closest horizontal approach of the centres, per segment then overall
    a2 = dx * dx + dy * dy
    u = np.clip(-(x0 * dx + y0 * dy) / np.maximum(a2, 1e-12), 0.0, 1.0)
    h = np.hypot(x0 + u * dx, y0 + u * dy)
    k = np.argmin(h, 1)
    uk = u[rows, k]
    return {"conflict": conflict, "t_in": t_in, "t_cpa": s[k] + uk * np.diff(s)[k],
            "h_cpa": h[rows, k], "v_cpa": np.abs(z0[rows, k] + uk * dz[rows, k])}


def iso(t: float) -> str:
    """UNIX seconds as ISO 8601 UTC with milliseconds."""
    return datetime.fromtimestamp(t, tz=UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def _pos(text: str, hi: float) -> Rule:
    return Rule("float", text, lo=0, lo_open=True, hi=hi)


PROBABILITY = Rule("float", "a probability > 0 and <= 1", lo=0, lo_open=True, hi=1)


@dataclass(frozen=True)
class AlertConfig:
    """When a pair alerts and when its alert closes: the one home of each of these settings (default, range,
    ``follow``/``nodes`` option and help, :mod:`rlstm_utils.core.settings`)."""

    min_h_m: float = setting(50.0, rule=_pos("a number of metres > 0 and <= 100,000", 1e5), option="--min-h",
                             help="horizontal separation minimum, metres (default %(default)g)", metavar="M")
    min_v_m: float = setting(15.0, rule=_pos("a number of metres > 0 and <= 10,000", 1e4), option="--min-v",
                             help="vertical separation minimum, metres (default %(default)g)", metavar="M")
    # at most one update line per alert per this many feed seconds; feed seconds without conflict before it closes
    update_s: float = setting(5.0, rule=_pos("a number of seconds > 0 and <= 86,400", 86_400))
    close_after_s: float = setting(6.0, rule=_pos("a number of seconds > 0 and <= 86,400", 86_400))
    p_alert: float = setting(
        0.02, rule=PROBABILITY, option="--p-alert", metavar="P",
        help="the probability probe opens an alert at this conflict probability (default %(default)g: chosen on "
             "validation encounters; 0.002 warns earlier and alerts on steady neighbours, docs/alerts.md)")
    p_clear: float = setting(
        0.005, rule=PROBABILITY, option="--p-clear", metavar="P",
        help="... and keeps it open while the probability stays at this or more (hysteresis; default %(default)g)")
    pair_correlation: float = setting(
        0.0, rule=Rule("float", "a correlation >= 0 and < 1", lo=0, hi=0.999999), option="--pair-correlation",
        metavar="RHO",
        help="the probability probe: treat two UAVs moving alike (same velocity) as erring alike, with this "
             "correlation at most (default %(default)g: independent errors; docs/alerts.md)")

    def __post_init__(self):
        check(self)

    @staticmethod
    def cross_checks(values: dict, label) -> list[str]:
        if values["p_clear"] > values["p_alert"]:
            return [f"{label('p_clear')} {values['p_clear']:g} must be at most {label('p_alert')} "
                    f"{values['p_alert']:g} (an alert opens at {label('p_alert')} and stays open down to "
                    f"{label('p_clear')})"]
        return []


# an alert record: its time, what the alert carries from its latest conflict, its state (then its id)
CARRIED = ("a", "b", "sub_airspace", "time_to_conflict_s", "predicted_horizontal_m", "predicted_vertical_m",
           "predictor", "probability")
FIELDS = ("t", *CARRIED, "state")
SCHEMA = 2        # the alert record's version, carried as "schema" (2: the operator's "ack" events, docs/screen.md)
ACK = "ack"       # an operator's acknowledgement: an event in the alerts file, never a state of the probe
# why an alert closed ("reason" of a closed record)
CLEARED, TRACK_LOST, END_OF_INPUT, STOPPED = "cleared", "track_lost", "end_of_input", "stopped"


def ack_record(alert: dict, by: str, wall: float) -> dict:
    """An operator's acknowledgement of ``alert`` (a record or an open alert) at UNIX time ``wall``."""
    return {"t": iso(wall), "a": alert["a"], "b": alert["b"], "state": ACK, "id": alert["id"], "by": by,
            "schema": SCHEMA}


def alert_id(a: str, b: str, t_open: float) -> str:
    """The id of the alert of pair (a, b) opened at feed time ``t_open``: the same in every run and on every
    node that sees the same reports, and never the same for two alerts (one pair has one open alert)."""
    return f"{a}-{b}-{iso(t_open)}"


class AlertBook:
    """Open alerts by pair; each new / update / closed record goes to ``out`` as it is raised: a sink with
    ``write_record(dict)`` (:mod:`.sink`) or a text stream (one JSON line each, flushed). Memory stays
    bounded over days: the open alerts, counts by state, and the last ``keep`` records."""

    def __init__(self, config: AlertConfig | None = None, out=None, keep: int = 100_000):
        from .sink import StreamSink

        self.config = config or AlertConfig()
        self.out = out if out is None or hasattr(out, "write_record") else StreamSink(out)
        self.open: dict[tuple[str, str], dict] = {}
        self.counts: Counter = Counter()                 # records emitted, by state
        self.written: deque = deque(maxlen=keep)         # the latest records (for callers and tests)
        self.acks = 0                                    # operators' acknowledgements written

    def _emit(self, alert: dict, state: str, t: float, reason: str | None = None) -> dict:
        rec = {"t": iso(t), **{k: alert.get(k) for k in CARRIED}, "state": state, "id": alert["id"], "schema": SCHEMA}
        if rec["probability"] is not None:       # compared unrounded (as the probe keeps pairs), written to 0.001
            rec["probability"] = round(rec["probability"], 3)
        if reason is not None:
            rec["reason"] = reason
        if self.out is not None:
            self.out.write_record(rec)
        self.written.append(rec)
        self.counts[state] += 1
        return rec

    def observe(self, now: float, found: list[dict]) -> list[dict]:
        """Record the conflicts ``found`` at feed time ``now``: dicts with ``a``, ``b``, ``t`` (UNIX s of
        the report that raised it), the geometry fields and ``probability`` (None from the radius probe);
        close alerts not seen for a while. A pair with a probability opens an alert at ``p_alert`` or more;
        an open alert is seen while it stays at ``p_clear`` or more (the probe passes those)."""
        emitted, seen = [], set()
        for c in found:
            a, b = c["a"], c["b"]
            key = (a, b) if a <= b else (b, a)
            alert = self.open.get(key)
            p = c.get("probability")
            if alert is None and p is not None and p < self.config.p_alert:
                continue
            seen.add(key)
            if alert is None:
                alert = self.open[key] = dict(c, a=key[0], b=key[1], id=alert_id(*key, c["t"]), last_emit=c["t"],
                                              last_seen=now)
                emitted.append(self._emit(alert, "new", c["t"]))
                continue
            alert.update(c, last_seen=now)
            alert["a"], alert["b"] = key                # the pair's order stays the sorted one
            if c["t"] - alert["last_emit"] >= self.config.update_s:
                alert["last_emit"] = c["t"]
                emitted.append(self._emit(alert, "update", c["t"]))
        for key in [k for k, al in self.open.items() if k not in seen
                    and now - al["last_seen"] >= self.config.close_after_s]:
            emitted.append(self._emit(self.open.pop(key), "closed", now, CLEARED))
        return emitted

    def drop(self, idents, now: float) -> list[dict]:
        """Close the alerts of tracks that are gone."""
        gone = set(idents)
        return [self._emit(self.open.pop(k), "closed", now, TRACK_LOST) for k in list(self.open)
                if k[0] in gone or k[1] in gone]

    def acknowledge(self, ident: str, by: str, wall: float) -> dict | None:
        """An operator acknowledged alert ``ident`` at UNIX time ``wall``: the record ``{"state": "ack", "by": ...}``
        written to ``out`` (not kept in :attr:`written`, which holds the probe's records); None if no alert of that
        id is open or among the latest records. Nothing of the probe changes."""
        known = next((a for a in self.open.values() if a["id"] == ident), None) or \
            next((r for r in reversed(self.written) if r["id"] == ident), None)
        if known is None:
            return None
        rec = ack_record(known, by, wall)
        if self.out is not None:
            self.out.write_record(rec)
        self.acks += 1
        return rec

    def close_all(self, now: float, reason: str = END_OF_INPUT) -> list[dict]:
        return [self._emit(self.open.pop(k), "closed", now, reason) for k in list(self.open)]


__all__ = [
    "ACK",
    "ack_record",
    "CAL_LAGS",
    "FIELDS",
    "AlertBook",
    "AlertConfig",
    "SCHEMA",
    "alert_id",
    "Radius",
    "calibrate",
    "calibrate_radius",
    "candidate_pairs",
    "detect",
    "iso",
    "path_at",
]


CAL_LAGS = (2.0, 4.0, 6.0, 8.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0)


def calibrate(predictor, df, lags=CAL_LAGS, level: float = 0.9) -> Radius:
    """``predictor``'s error radii at ``lags`` seconds after a report, calibrated on the tidy
    table ``df`` (training data: true positions where it has them) over every window the
    service would show it (:func:`.predict.errors_at`): a motion model sees windows of any
    length from 2 points, a learned predictor (``kind == "learned"``) full windows of its ``window``
    points, or from its ``min_points`` (:func:`.predict.shown_windows`)."""
    from .predict import errors_at, shown_windows

    if not 0 <= level < 1:
        raise ValueError(f"level must be in [0, 1), not {level!r}")
    if level == 0:                         # no radius: the bare minima (not the infinite 0-th quantile)
        zero = tuple(0.0 for _ in lags)
        return Radius(lags=tuple(float(v) for v in lags), horizontal=zero, vertical=zero, level=0.0,
                      predictor=predictor.name)
    eh, ev = errors_at(predictor, df, lags, **shown_windows(predictor))
    return Radius(lags=tuple(float(v) for v in lags), horizontal=tuple(calibrate_radius(eh, level).tolist()),
                  vertical=tuple(calibrate_radius(ev, level).tolist()), level=level, predictor=predictor.name)
