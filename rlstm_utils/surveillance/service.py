"""The data processing centre: a :class:`Service` that owns tracks, predictors and alerts.

It is advanced one message at a time (:meth:`Service.step`, a parsed record or
a raw SBS line) and driven by the messages' own timestamps, never the wall
clock: the feed clock (:mod:`.clock`) is the latest accepted report time, and a
report far ahead of it (or, live, of the wall clock) is dropped as
``future_time`` without moving it. Reports are gathered into batches of
``tick_s`` feed seconds; at the end of each batch, in a fixed order:

1. tracks silent for ``expire_s`` are dropped (their alerts closed);
2. every track that received a report is predicted, all together
   (:func:`.predict.predict_tracks`);
3. every pair of recently reported tracks is probed for conflicts over the
   look-ahead (:func:`.conflicts.detect`) and the alert book updated.

With ``tick_grid`` the batches lie on a fixed grid of feed time instead: batch k
holds the reports of [k tick_s, (k + 1) tick_s) (:class:`.clock.TickGrid`), it is
closed by the first admitted report at or past its boundary, and expiry, the
probe and the alert times use the boundary as "now". Any process that sees the
same admitted report times closes the same batches at the same instants, so
the nodes of :mod:`rlstm_utils.nodes` (each fed its batches whole by a router,
:meth:`Service.add_batch`) alert exactly as one service does on the whole feed.
In this mode every admitted report moves the feed clock (whether or not its
track keeps it), as the router's clock does. A replay's batch waits for the
next report, so a replay gives the same batches however slowly it runs. Live
(``live``), a batch that no report has closed by ``flush_after_s`` wall seconds
after the feed should have reached its boundary (a silent feed, the last UAVs
landed) is closed at its boundary all the same, checked at every message and
at the feed's heartbeat: :meth:`.clock.TickGrid.due`, the rule the router of
:mod:`rlstm_utils.nodes` applies. A report that comes later with a time before
that boundary joins the next batch, counted as ``late_for_batch`` (a report
behind a boundary already closed always has), so nothing is dropped for it.

Latency per report is measured from the moment :meth:`step` received it to the
end of the batch that published its prediction and conflict probe
(``time.perf_counter``). A status line goes to the log every
``status_every_s`` wall seconds; :meth:`summary` is the final account. Wall
time serves liveness only: ``feed_silent`` in the status once no data came for
``silent_after_s`` wall seconds.
"""
from __future__ import annotations

import argparse
import logging
import time
import zoneinfo
from collections import Counter, deque
from collections.abc import Iterable
from contextlib import nullcontext
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from typing import TextIO

import numpy as np

from ..core import settings, validate
from ..core.errors import CapacityError, ConfigError
from ..core.settings import check, setting
from ..core.threads import one_blas_thread
from ..core.validate import Rule
from ..feeds.sbs import Callsign, Parser, Position, Velocity, Zone
from . import predict, probability
from .clock import ClockConfig, FeedClock, TickGrid
from .conflicts import (
    END_OF_INPUT,
    SCHEMA,
    STOPPED,
    AlertBook,
    AlertConfig,
    Radius,
    candidate_chunks,
    detect,
    pair_order,
    path_at,
)
from .tracks import TrackConfig, Tracks
from .uncertainty import FLOOR_H_M, FLOOR_V_M, Spread, track_scale

log = logging.getLogger(__name__)

FEED_LOST = "feed_lost"          # why a run ended (and its open alerts closed): the live feed was lost


def _zone(text: str) -> str | None:
    """``--sbs-tz``: an IANA time zone (None for UTC, in any case)."""
    if text.strip().upper() == "UTC":
        return None
    try:
        Zone(text)
    except (ValueError, zoneinfo.ZoneInfoNotFoundError):
        raise argparse.ArgumentTypeError(f"expected a time zone such as UTC or Europe/Paris, not {text!r}") from None
    return text


_SECONDS = "a number of seconds > 0 and <= 60"


@dataclass(frozen=True)
class ServiceConfig:
    """The service's settings; those with an option are ``follow``'s and ``nodes``' too
    (:mod:`rlstm_utils.core.settings`: their default, range and help live here). ``probe`` defaults to the radius
    probe, which needs no calibration; ``follow`` runs the probability probe (:class:`.setup.FollowConfig`)."""

    tracks: TrackConfig = field(default_factory=TrackConfig)
    alerts: AlertConfig = field(default_factory=AlertConfig)
    lookahead_s: tuple = setting(      # horizons after the next reports, seconds
        predict.LOOKAHEAD_S, option="--horizons", metavar="S,S,...",
        parse=lambda text: settings.seconds_list(text, validate.MAX_HORIZON_S),
        rule=Rule("seconds", f"look-ahead seconds, each > 0 and <= {validate.MAX_HORIZON_S:g}, none twice", lo=0,
                  lo_open=True, hi=validate.MAX_HORIZON_S),
        help="look-ahead seconds after the next two reports (default 10,20,30)")
    next_reports: int = setting(predict.HORIZON, rule=Rule("int", "an integer >= 1", lo=1))  # the paper's next
    window: int = setting(predict.WINDOW, rule=Rule("int", "an integer >= 2", lo=2))   # points per window
    tick_s: float = setting(1.0, rule=Rule("float", _SECONDS, lo=0, lo_open=True, hi=60), option="--tick",
                            help="feed seconds per batch (the batch grid; default %(default)g)")
    tick_grid: bool = setting(         # batches on whole multiples of tick_s, probed at their boundary
        False, rule=Rule("bool", "True or False"), option="--tick-grid", flag=True,
        help="batches on whole seconds of feed time, probed at their boundary, as the nodes of `nodes` batch "
             "(docs/scale.md): the single-process reference of a multi-node deployment")
    flush_after_s: float | None = setting(     # live, tick_grid: wall seconds past its boundary an open batch
        1.0, rule=Rule("float", "a number of seconds >= 0 (off, None in code: never)", lo=0, special=(None,)),
        option="--flush-after", metavar="S", parse=settings.seconds_or_off,
        help="with a batch grid, live (--sbs): wall seconds an open batch waits past its boundary for a report to "
             "close it before it is published without one (default 1; 'off': it waits for the next report, for "
             "ever on a silent feed)")
    probe_step_s: float = setting(2.0, rule=Rule("float", "a number of seconds > 0", lo=0, lo_open=True))
    max_age_s: float = setting(10.0, rule=Rule("float", "a number of seconds > 0", lo=0, lo_open=True))  # older:
    # tracks silent longer are not probed
    probe: str = "radius"                     # "radius": minima inflated by error radii; "probability"
    clock: ClockConfig = field(default_factory=ClockConfig)   # what may move the feed clock
    live: bool = setting(False, rule=Rule("bool", "True or False"))   # a receiver's feed: wall clock bounds too
    sbs_zone: str | None = setting(   # time zone of the SBS stamps (None: UTC; dump1090-mutability: local)
        None, rule=Rule("str", "an IANA time zone name (None: UTC)", special=(None,)), option="--sbs-tz",
        metavar="ZONE", parse=_zone,
        help="time zone of the SBS time stamps (default UTC): dump1090-mutability stamps its receiver's local time, "
             "e.g. Europe/Paris (reports stamped hours ahead of UTC are dropped as future_time)")
    silent_after_s: float = setting(  # wall seconds without data after which the feed is "silent"
        15.0, rule=Rule("float", "a number of seconds > 0", lo=0, lo_open=True), option="--idle-timeout",
        help="wall seconds without data after which a connection counts as dead (dropped, and retried per "
             "--reconnect) and the status says the feed is silent (default %(default)g)")
    status_every_s: float = setting(  # wall seconds between status lines (0: none)
        10.0, rule=Rule("float", "a number of seconds >= 0 (0: no status lines)", lo=0), option="--status-every",
        help="seconds between status lines on stderr (default %(default)g; 0: none)")

    def __post_init__(self):
        for name, cls in (("tracks", TrackConfig), ("alerts", AlertConfig), ("clock", ClockConfig)):
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(f"ServiceConfig: {name} must be {cls.__name__}, not {getattr(self, name)!r}")
        if isinstance(self.lookahead_s, list):
            object.__setattr__(self, "lookahead_s", tuple(self.lookahead_s))
        if not isinstance(self.lookahead_s, tuple):
            raise ConfigError(f"ServiceConfig: lookahead_s must be a tuple of seconds, not {self.lookahead_s!r}")
        check(self)
        if self.sbs_zone is not None:
            try:
                object.__setattr__(self, "sbs_zone", _zone(self.sbs_zone))     # "utc": None, as on the command line
            except argparse.ArgumentTypeError as exc:
                raise ConfigError(f"ServiceConfig: sbs_zone: {exc}") from None


PAIR_CHUNK = 50_000     # candidate pairs probed at once: the probe's working set is bounded by it, not by n^2
# pairs the probe keeps in one batch (within reach of a conflict) at most: each is an alert to hold and write, so
# beyond this the memory grows with them (1,344 MB at 5,000 UAVs in one cell) and no operator could read them
MAX_KEPT = 200_000


def _in_chunks(fn, pairs: np.ndarray, chunk: int) -> dict:
    """``fn`` (pairs -> dict of per-pair arrays) over ``pairs`` ``chunk`` at a time, its arrays joined: the
    same arrays as one call, in a working set of ``chunk`` pairs (dense traffic has ~n^2 / 2 candidates)."""
    return _join([fn(pairs[lo:lo + chunk]) for lo in range(0, max(len(pairs), 1), chunk)])


def _join(parts: list[dict]) -> dict:
    """Dicts of per-pair arrays joined, key by key."""
    if len(parts) == 1:
        return parts[0]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _ms(values) -> dict:
    if not len(values):
        return {"p50": None, "p95": None, "p99": None}
    p = np.percentile(np.asarray(values) * 1e3, [50, 95, 99])
    return {"p50": round(float(p[0]), 3), "p95": round(float(p[1]), 3), "p99": round(float(p[2]), 3)}


class Service:
    """Tracks, predictors and alerts for one feed. ``motion``: the motion model (default ``cv``);
    ``learned``: an optional learned predictor for long-enough tracks; ``radius``: error radii
    per predictor name; ``alerts_out``: where alert JSON lines go."""

    pair_chunk = PAIR_CHUNK          # candidate pairs probed at once (a test sets an instance's small)
    max_kept = MAX_KEPT              # pairs kept in one batch at most (more: CapacityError)

    def __init__(self, config: ServiceConfig | None = None, motion: predict.Predictor | None = None,
                 learned: predict.Predictor | None = None, radius: dict[str, Radius] | None = None,
                 alerts_out: TextIO | None = None, origin: tuple[float, float] | None = None,
                 spread: dict[str, Spread] | None = None):
        cfg = config or ServiceConfig()
        keep = int(getattr(learned, "window", 0))           # the history a learned predictor looks at
        if keep > cfg.tracks.capacity:
            cfg = replace(cfg, tracks=replace(cfg.tracks, capacity=keep))
        self.config = cfg
        self.skipped: Counter = Counter()        # lines and reports refused, by kind
        self.stats: Counter = Counter()          # messages, reports, batches, predictions
        self.parser = Parser(self.skipped, cfg.sbs_zone)
        self.tracks = Tracks(cfg.tracks, origin, self.skipped)
        self.motion = motion or predict.motion("cv")
        self.learned = learned
        if hasattr(learned, "reset"):
            learned.reset()                      # an online learned predictor starts each feed afresh
        self.radius = dict(radius or {})
        self.spread = dict(spread or {})          # the probability probe's calibration, per predictor name
        if cfg.probe not in ("radius", "probability"):
            raise ValueError(f"probe must be 'radius' or 'probability', not {cfg.probe!r}")
        self.alerts = AlertBook(cfg.alerts, alerts_out)
        self.s = np.arange(0.0, max(cfg.lookahead_s) + 1e-6, cfg.probe_step_s)
        if self.s[-1] < max(cfg.lookahead_s):
            self.s = np.append(self.s, max(cfg.lookahead_s))
        self.clock = FeedClock(cfg.clock, live=cfg.live)
        self.now = self.clock.now                # feed clock: latest accepted report time
        self.last_data = time.perf_counter()     # wall time of the latest data (liveness only)
        self.batch_end: float | None = None
        self.grid = TickGrid(cfg.tick_s, cfg.flush_after_s if cfg.live else None) if cfg.tick_grid else None
        self.probed_at = -np.inf                 # feed time of the latest batch processed
        self.batch_wall: float | None = None
        self.dirty: set[int] = set()
        self.arrivals: list[float] = []
        self.latency: deque = deque(maxlen=200_000)
        self.batch_latency: deque = deque(maxlen=20_000)
        self.names: list[str] = []
        self._size = 0
        self._resize()
        self.started = self._last_status = time.perf_counter()
        self.reason: str | None = None           # why the run ended (None while it runs)
        self._status_reports = 0

    # -- per-slot prediction state, grown with the track pool
    def _resize(self) -> None:
        n, H = len(self.tracks.buf), self.config.next_reports + len(self.config.lookahead_s)
        if n == self._size:
            return
        grow = n - self._size
        for name, shape, fill in (("pred_tau", (H,), 0.0), ("pred_xyz", (H, 3), 0.0), ("pred_last", (3,), 0.0),
                                  ("pred_sh", (H,), 0.0), ("pred_sv", (H,), 0.0),
                                  ("pred_t", (), -np.inf), ("pred_version", (), -1), ("pred_name", (), 0),
                                  ("pred_ok", (), False)):
            old = getattr(self, name, None)
            dtype = type(fill) if not isinstance(fill, float) else float
            new = np.full((grow, *shape), fill, dtype)
            setattr(self, name, new if old is None else np.concatenate([old, new]))
        self._size = n

    def _tau_of(self, T: np.ndarray) -> np.ndarray:
        return predict.horizons(T, self.config.next_reports, self.config.lookahead_s)

    def _radius(self, name: str) -> Radius:
        if name not in self.radius:
            log.warning("no error radius for predictor %r: conflicts use the bare minima", name)
            self.radius[name] = Radius.zero()
        return self.radius[name]

    def step(self, message) -> list[dict]:
        """Take one message (a :class:`rlstm_utils.feeds.sbs.Position` / :class:`rlstm_utils.feeds.sbs.Callsign`, or a
        raw SBS line);
        returns the alert records it caused."""
        arrival = time.perf_counter()
        emitted: list[dict] = []
        if not isinstance(message, (Position, Callsign, Velocity)):
            if message.strip():                  # an empty line is the feed's heartbeat, not data
                self.last_data = arrival
            message = self.parser.line(message)
            if message is None:      # skipped or heartbeat: a chance to publish a waiting batch
                emitted = self._stale(arrival)
                self._status(arrival)
                return emitted
        else:
            self.last_data = arrival
        if self.grid is not None:                # live: a batch past its wall-time allowance closes first
            emitted = self._stale(arrival)
        self.stats["messages"] += 1
        if isinstance(message, Callsign):
            self.tracks.set_callsign(message.hex, message.callsign)
            return emitted
        if isinstance(message, Velocity):
            self.tracks.set_velocity(message.hex, message.speed)
            self.stats["velocities"] += 1
            return emitted
        jumps = self.clock.jumps
        refused = self.clock.admit(message.t)
        self.now = self.clock.now                # a persistent jump moves it (and only that)
        if self.grid is not None:
            end = None if refused is not None else self.grid.cross(message.t, self.clock.jumps != jumps, arrival)
            if end is not None:
                emitted += self._process(end)
            if refused is None:
                self.clock.advance(message.t)    # every admitted report, as a router's clock
                self.now = self.clock.now
        elif self.clock.jumps != jumps and self.batch_end is not None:
            emitted = self._process()            # the batch open on the old time ends here (and drops the
                                                 # tracks left ahead of the clock), not at a time never reached
        if refused is not None:
            self.skipped[refused] += 1
            emitted += self._stale(arrival)
            self._status(arrival)
            return emitted
        if self.grid is None and self.batch_end is not None and message.t >= self.batch_end:
            emitted += self._process()
        slot = self.tracks.add(message)
        if slot is not None:
            self.stats["reports"] += 1
            self.clock.advance(message.t)
            self.now = self.clock.now
            if self.batch_end is None:
                self.batch_end, self.batch_wall = message.t + self.config.tick_s, arrival
            self.dirty.add(slot)
            self.arrivals.append(arrival)
        else:                        # refused by its track (a duplicate, a report back in time)
            emitted += self._stale(arrival)
        self._status(arrival)
        return emitted

    def _stale(self, arrival: float) -> list[dict]:
        """Publish the open batch if it has waited more than ``tick_s`` wall seconds (a line that is no
        report, or a report refused, never closes it on feed time: a feed resent from its start would hold
        its alerts back). With ``tick_grid``, live only: close it at its boundary once it has waited
        ``flush_after_s`` past it (:meth:`.clock.TickGrid.due`, the rule the router of ``nodes`` applies)."""
        if self.grid is not None:
            end = self.grid.due(arrival)
            return [] if end is None else self._process(end)
        if self.batch_wall is not None and arrival - self.batch_wall > self.config.tick_s:
            return self._process()
        return []

    def add_batch(self, records: Iterable, boundary: float, clock_now: float | None = None) -> list[dict]:
        """One batch closed elsewhere: ``records`` (parsed, already admitted by a feed clock on the same
        :class:`.clock.TickGrid`, in feed order) taken one by one, then the batch processed at ``boundary``.
        ``clock_now``: that clock's time when it closed the batch (what expiry of tracks left ahead uses).
        The alert records it caused."""
        arrival = time.perf_counter()
        self.last_data = arrival
        for message in records:
            self.stats["messages"] += 1
            if isinstance(message, Callsign):
                self.tracks.set_callsign(message.hex, message.callsign)
            elif isinstance(message, Velocity):
                self.tracks.set_velocity(message.hex, message.speed)
                self.stats["velocities"] += 1
            else:
                slot = self.tracks.add(message)
                if slot is not None:
                    self.stats["reports"] += 1
                    self.dirty.add(slot)
                    self.arrivals.append(arrival)
                self.clock.advance(message.t)
        if clock_now is not None:
            self.clock.now = clock_now
        self.now = self.clock.now
        emitted = self._process(boundary)
        self._status(arrival)
        return emitted

    def _process(self, at: float | None = None) -> list[dict]:
        """The end of a batch, at feed time ``at`` (with ``tick_grid``, its boundary; else the feed clock)."""
        t0 = time.perf_counter()
        now = self.now if at is None else at
        self.probed_at = now
        expired = self.tracks.expire(now, ahead=self.clock.behind())
        emitted = self.alerts.drop(expired, now)
        for ident in expired if hasattr(self.learned, "forget") else ():
            self.learned.forget(ident)           # an online learned predictor's per-track state
        self._resize()
        tr = self.tracks
        if tr.grid.origin is None:               # no confirmed track yet: nothing to place on the plane
            self.dirty = {s for s in self.dirty if tr.count[s] > 0}
            return self._done(t0, emitted)
        slots = np.array(sorted(s for s in self.dirty if tr.count[s] > 0), int)
        ok = slots[tr.points(slots) >= 2]
        self.pred_ok[slots] = False
        if len(ok):
            tau, pred, names = predict.predict_tracks(tr, ok, self._tau_of, self.motion, self.learned,
                                                      window=self.config.window)
            x, y = tr.grid.xy(pred[..., 0], pred[..., 1])
            self.pred_xyz[ok] = np.stack([x, y, pred[..., 2]], -1)
            self.pred_tau[ok] = tau
            last = tr.last(ok)
            self.pred_last[ok] = np.stack([*tr.grid.xy(last[:, 1], last[:, 2]), last[:, 3]], -1)
            self.pred_t[ok] = last[:, 0]
            if self.config.probe == "probability":
                self.pred_sh[ok], self.pred_sv[ok] = self._scales(ok, tau, names)
            self.pred_version[ok] = tr.version[ok]
            for name in set(names):
                if name not in self.names:
                    self.names.append(name)
            self.pred_name[ok] = [self.names.index(n) for n in names]
            self.pred_ok[ok] = True
            self.stats["predictions"] += len(ok)
            self.stats.update(f"predicted_by_{n}" for n in names)
        self.dirty.clear()
        emitted += self._probe(now)
        return self._done(t0, emitted)

    def _done(self, t0: float, emitted: list[dict]) -> list[dict]:
        t1 = time.perf_counter()
        self.latency.extend(t1 - a for a in self.arrivals)
        self.arrivals.clear()
        self.batch_latency.append(t1 - t0)
        self.stats["batches"] += 1
        self.batch_end = self.batch_wall = None
        return emitted

    def _scales(self, slots: np.ndarray, tau: np.ndarray, names: list[str]) -> tuple[np.ndarray, np.ndarray]:
        """Each track's own scale at its horizons ``tau``: its predictor's own (:func:`.uncertainty.scale_of`, on
        the windows it predicted from), else the line fit of its last ``window`` points (fewer while it has
        fewer), grouped by window length."""
        tr = self.tracks
        sh, sv = np.zeros(tau.shape), np.zeros(tau.shape)
        names = np.asarray(names)
        own = np.zeros(len(slots), bool)
        for model in (self.learned, self.motion):
            if model is None or not callable(getattr(model, "scale", None)):
                continue
            k = np.flatnonzero(names == model.name)
            if len(k):
                X, T = tr.windows(slots[k], int(model.window), pad=bool(getattr(model, "pads", False)))
                with one_blas_thread():
                    sh[k], sv[k] = model.scale(X, T, tau[k])
                own[k] = True
        n_pts = np.minimum(tr.points(slots), self.config.window)
        for w in np.unique(n_pts[~own]):
            k = np.flatnonzero((n_pts == w) & ~own)
            X, T = tr.windows(slots[k], int(w))
            sh[k], sv[k] = track_scale(X, T, tau[k])
        return sh, sv

    def _spread(self, name: str) -> Spread:
        if name not in self.spread:
            raise ValueError(f"the probability probe has no calibration (spread) for predictor {name!r}")
        return self.spread[name]

    def _sigmas(self, act: np.ndarray, lag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-axis Gaussian sigmas (N, S) of the active tracks at ``lag``: their scales, interpolated over
        their horizons (the floor at lag 0), times their predictor's calibrated factor."""
        scales = np.stack([self.pred_sh[act], self.pred_sv[act], np.zeros(self.pred_sh[act].shape)], -1)
        at0 = np.broadcast_to([FLOOR_H_M, FLOOR_V_M, 0.0], (len(act), 3))
        scale_h, scale_v, _ = path_at(self.pred_tau[act], scales, at0, lag).transpose(2, 0, 1)
        gh, gv = np.zeros(lag.shape), np.zeros(lag.shape)
        for k in np.unique(self.pred_name[act]):
            m = self.pred_name[act] == k
            gh[m], gv[m] = self._spread(self.names[k]).sigma(lag[m], scale_h[m], scale_v[m])
        return gh, gv

    def _probe(self, now: float) -> list[dict]:
        """Conflict probe of every recently reported, predicted track against the others."""
        cfg, tr = self.config, self.tracks
        n = self._size
        act = np.flatnonzero(self.pred_ok & (self.pred_version == tr.version[:n]) & (tr.count[:n] > 0)
                             & (now - self.pred_t <= cfg.max_age_s))
        found = []
        if len(act) >= 2:
            lag = (now - self.pred_t[act])[:, None] + self.s
            pos = path_at(self.pred_tau[act], self.pred_xyz[act], self.pred_last[act], lag)
            by_probability = cfg.probe == "probability"
            rh, rv = np.zeros(lag.shape), np.zeros(lag.shape)
            if by_probability:
                gh, gv = self._sigmas(act, lag)
                rh = probability.NEGLIGIBLE_Z * gh              # further than that a pair cannot matter
            else:
                for k in np.unique(self.pred_name[act]):
                    m = self.pred_name[act] == k
                    rh[m], rv[m] = self._radius(self.names[k]).at(lag[m])
            move = np.hypot(*(pos[..., :2] - pos[:, :1, :2]).transpose(2, 0, 1)).max(1)
            reach = move + rh.max(1) + cfg.alerts.min_h_m / 2
            stretch = tr.grid.path_stretch(pos)
            reach = reach * stretch               # true metres, searched on the plane
            frame = tr.grid.jacobian(pos[..., 0], pos[..., 1])      # each track's local map, once per batch
            if by_probability:                # the probability; the centres' geometry of the pairs it keeps
                floor = min(cfg.alerts.p_clear, cfg.alerts.p_alert)

                def kept(pc):
                    rho = probability.motion_correlation(pos, self.s, pc, cfg.alerts.pair_correlation)
                    p = probability.probe(pos, self.s, gh, gv, pc, cfg.alerts.min_h_m, cfg.alerts.min_v_m,
                                          grid=tr.grid, rho=rho, stretch=stretch, frame=frame, floor=floor)
                    keep = p["probability"] >= floor
                    return {"pairs": pc[keep], **{k: v[keep] for k, v in p.items()}}
            else:
                def kept(pc):
                    d = detect(pos, self.s, rh, rv, pc, cfg.alerts.min_h_m, cfg.alerts.min_v_m, grid=tr.grid,
                               frame=frame)
                    return {"pairs": pc[d["conflict"]], **{k: v[d["conflict"]] for k, v in d.items()}}
            parts, n_probed, n_kept = [], 0, 0
            for pc in candidate_chunks(pos[:, 0, :2], reach, self.pair_chunk):
                n_probed += len(pc)
                parts.append(_in_chunks(kept, pc, self.pair_chunk))
                n_kept += len(parts[-1]["pairs"])
                if n_kept > self.max_kept:
                    raise CapacityError(self._too_dense(pos[:, 0, :2], n_kept, now))
            res = _join(parts)
            order = pair_order(res["pairs"])               # the pairs in (i, j) order, however they were found
            res = {k: v[order] for k, v in res.items()}
            pairs = res.pop("pairs")
            if by_probability:
                prob, zero = res, np.zeros(lag.shape)
                res = _in_chunks(lambda pc: detect(pos, self.s, zero, zero, pc, cfg.alerts.min_h_m, cfg.alerts.min_v_m,
                                                   grid=tr.grid, frame=frame), pairs, self.pair_chunk)
                res["conflict"], res["t_in"] = np.ones(len(pairs), bool), prob["t_max"]
            hit = np.flatnonzero(res["conflict"])
            pi, pj = pairs[hit, 0], pairs[hit, 1]
            i, j = act[pi], act[pj]
            t_rep = np.maximum(self.pred_t[i], self.pred_t[j])
            mid = 0.5 * (pos[pi, 0, :2] + pos[pj, 0, :2])
            cells = tr.grid.cells_xy(mid[:, 0], mid[:, 1])
            ttc = np.round(res["t_in"][hit] + now - t_rep, 1).tolist()
            h, v = np.round(res["h_cpa"][hit], 1).tolist(), np.round(res["v_cpa"][hit], 1).tolist()
            hexes, names = tr.hex_of, self.names
            probs = prob["probability"][hit].tolist() if by_probability else [None] * len(hit)   # rounded when written
            found = [{"a": hexes[si], "b": hexes[sj], "t": tk, "sub_airspace": ck, "time_to_conflict_s": xk,
                      "predicted_horizontal_m": hk, "predicted_vertical_m": vk,
                      "predictor": names[ni] if ni == nj else f"{names[ni]}+{names[nj]}", "probability": pk}
                     for si, sj, tk, ck, xk, hk, vk, ni, nj, pk in zip(
                         i.tolist(), j.tolist(), t_rep.tolist(), cells, ttc, h, v,
                         self.pred_name[i].tolist(), self.pred_name[j].tolist(), probs)]
        if len(act) >= 2:
            self.stats["probed_pairs"] += n_probed
            self.stats["kept_pairs_max"] = max(self.stats["kept_pairs_max"], n_kept)     # the densest batch
        return self.alerts.observe(now, found)

    def _too_dense(self, xy: np.ndarray, kept: int, now: float) -> str:
        cells = len(set(self.tracks.grid.cells_xy(xy[:, 0], xy[:, 1])))
        where = f"{cells:,} cell{'s' * (cells != 1)} of {self.config.tracks.grid_m:g} m"
        return (f"traffic denser than the service holds: at feed time {datetime.fromtimestamp(now, UTC):%H:%M:%S} "
                f"{len(xy):,} tracks in {where} gave more than {kept:,} pairs within reach of a conflict in one batch; "
                f"it holds {self.max_kept:,} (2,000 UAVs in one square kilometre give ~150,000): split the airspace "
                "over nodes, or follow fewer tracks per process")

    def finish(self, reason: str | None = None) -> list[dict]:
        """Publish the batch still open and close every alert: at the end of the input, or with
        ``reason`` (``"stopped"``: a signal) when the service is stopped before it."""
        if self.grid is not None:
            end, self.grid.end = self.grid.end, None
            emitted = [] if end is None else self._process(end)
            return emitted + self.close(self.probed_at, reason)
        emitted = self._process() if self.arrivals or self.dirty else []
        return emitted + self.close(self.now, reason)

    def close(self, t: float, reason: str | None = None) -> list[dict]:
        """Close every open alert at feed time ``t`` (none before any report): ``end_of_input`` or ``reason``."""
        if not np.isfinite(t):
            return []
        return self.alerts.close_all(t, *(() if reason is None else (reason,)))

    def stop(self, reason: str = STOPPED, why: str | None = None, process: bool = True) -> dict:
        """Stopped before the input ended (SIGTERM, Ctrl-C: ``stopped``; a live feed lost: ``feed_lost``): open
        alerts closed with ``reason``; the summary, whose ``reason`` is ``why`` (default ``reason``). Without
        ``process`` the batch still open is dropped, not probed (it is what could not be held)."""
        if process:
            self.finish(reason)
        else:
            self.close(self.probed_at if self.grid is not None else self.now, reason)
        self.reason = why or reason
        summary = self.summary()
        log.info("stopped: %s", self._line(summary))
        return summary

    def run(self, messages: Iterable, duration: float | None = None, guard=nullcontext, observe=None) -> dict:
        """Step through ``messages`` until they end (or ``duration`` wall seconds pass); the summary.
        Each message is handled inside ``guard()`` (:meth:`.signals.Signals.critical` holds signals);
        ``observe(service)`` is called after each (the operator's screen, :mod:`rlstm_utils.screen`)."""
        deadline = None if duration is None else time.perf_counter() + duration
        ended = END_OF_INPUT
        for message in messages:
            with guard():
                self.step(message)
                if observe is not None:
                    observe(self)
            if deadline is not None and time.perf_counter() >= deadline:
                log.info("stopping after %.0f s (--duration)", duration)
                ended = "duration"
                break
        self.finish()
        self.reason = ended
        summary = self.summary()
        log.info("finished: %s", self._line(summary))
        return summary

    def summary(self) -> dict:
        """Everything counted so far, as a JSON-ready dict."""
        wall = time.perf_counter() - self.started
        tr = self.tracks
        return {
            "wall_s": round(wall, 3), "feed_time": None if not np.isfinite(self.now) else self.now,
            "messages": self.stats["messages"], "reports": self.stats["reports"],
            "reports_per_s": round(self.stats["reports"] / wall, 1) if wall > 0 else None,
            "uavs_followed": len(tr), "tracks_started": tr.events["new"], "track_events": dict(tr.events),
            "skipped": dict(sorted(self.skipped.items())), "skipped_total": sum(self.skipped.values()),
            "batches": self.stats["batches"], "predictions": self.stats["predictions"],
            **({} if self.grid is None else {"batches_flushed": self.grid.flushes, "late_for_batch": self.grid.late}),
            "predicted_by": {k.removeprefix("predicted_by_"): v for k, v in self.stats.items()
                          if k.startswith("predicted_by_")},
            "probed_pairs": self.stats["probed_pairs"],
            "latency_ms": _ms(self.latency), "batch_ms": _ms(self.batch_latency),
            "alerts": dict(self.alerts.counts), "alerts_open": len(self.alerts.open),
            "alerts_acknowledged": self.alerts.acks, "alert_schema": SCHEMA,
            "origin": None if tr.grid.origin is None else list(tr.grid.origin), "clock_jumps": self.clock.jumps,
            "feed_silent": time.perf_counter() - self.last_data > self.config.silent_after_s,
            "reason": self.reason,
            "probe": self.config.probe,
            "radius": {k: r.to_dict() for k, r in self.radius.items()},
            "spread": {k: r.to_dict() for k, r in self.spread.items()}}

    @staticmethod
    def _line(s: dict) -> str:
        lat = s["latency_ms"]
        p = "n/a" if lat["p50"] is None else f"{lat['p50']:.2f}/{lat['p95']:.2f}/{lat['p99']:.2f} ms"
        return (f"{s['tracks_started']} tracks ({s['uavs_followed']} active now), {s['reports']} reports, "
                f"latency p50/p95/p99 {p}, "
                f"{s['skipped_total']} skipped {s['skipped']}, alerts {s['alerts']}")

    def _status(self, wall: float) -> None:
        every = self.config.status_every_s
        if not every or wall - self._last_status < every:
            return
        rate = (self.stats["reports"] - self._status_reports) / (wall - self._last_status)
        self._last_status, self._status_reports = wall, self.stats["reports"]
        log.info("%.0f reports/s; %s", rate, self._line(self.summary()))


__all__ = ["FEED_LOST", "Service", "ServiceConfig"]
