"""The feed clock: the service's "now", in feed time, that one bad timestamp cannot move.

The clock is the latest accepted report time, as before, but a report is accepted only if it is not
far ahead of the clock (``future_s``) -- and, on a live feed, not far ahead of the wall clock either,
since a receiver stamps its messages with its own clock. A burst of reports stamped hours ahead (a
receiver's clock glitch) is therefore dropped and counted as ``future_time`` and the clock stays.

A real jump of feed time (a replay of two recordings back to back, a receiver restarted a day later)
looks the same at first, so the clock follows a jump only when it *persists*: when every report for
``settle_s`` seconds of their own time (and at least ``settle_reports`` of them) agrees that time has
moved on, with no report near the old clock in between. The same rule in the other direction undoes
a clock that was pulled ahead by the very first reports: reports from far behind the clock that
persist move it back. Expiry and staleness then keep working on the feed's real time.

The rule depends on the messages only (and the wall clock only when ``live``), so a replay gives the
same clock, report for report, every time.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ClockConfig:
    future_s: float = 600.0       # a report this far ahead of the clock (or the wall clock, live) is suspect
    settle_s: float = 10.0        # feed seconds a jump must persist before the clock follows it
    settle_reports: int = 5       # ... and at least this many reports in a row


class FeedClock:
    """``now``: the latest accepted report time; :meth:`admit` says whether a report may move it."""

    def __init__(self, config: ClockConfig | None = None, live: bool = False, wall=time.time):
        self.config = config or ClockConfig()
        self.live, self.wall = live, wall
        self.now = -math.inf
        self.jumps = 0                       # times the clock followed a persistent jump
        self._run: list[float] = []          # the current run of reports far from the clock
        self._side = 0                       # +1 ahead of the clock, -1 behind it
        self.warned = False                  # the wall-clock warning was logged

    def admit(self, t: float) -> str | None:
        """None if a report at ``t`` is on the feed's time (then :meth:`advance` it once it is kept), else
        why not: ``"future_time"`` (ahead of the clock or the wall clock; the clock does not move)."""
        cfg = self.config
        if self.live and t > self.wall() + cfg.future_s:
            if not self.warned:              # said once: a whole feed this far ahead is a stamp's time zone
                self.warned = True
                log.warning("a report stamped %.1f h ahead of this machine's clock is dropped (future_time); if "
                            "the whole feed is, its receiver stamps local time (dump1090-mutability): give "
                            "follow --sbs-tz, e.g. Europe/Paris", (t - self.wall()) / 3600)
            return "future_time"             # no receiver reports from the future
        if not math.isfinite(self.now):
            return None
        side = 1 if t > self.now + cfg.future_s else -1 if t < self.now - cfg.future_s else 0
        if side == 0:
            self._run.clear()                # a report on time: any run of outliers was a glitch
            return None
        if side != self._side:
            self._run.clear()
            self._side = side
        self._run.append(t)
        if len(self._run) >= cfg.settle_reports and max(self._run) - min(self._run) >= cfg.settle_s:
            self.now = min(self._run) if side > 0 else max(self._run)   # the feed really moved: follow it
            self.jumps += 1
            self._run.clear()
            return None
        return "future_time" if side > 0 else None    # a report far behind is judged by its own track

    def advance(self, t: float) -> None:
        """A kept report at ``t``: the clock is the latest of them (never moved back but by a jump)."""
        self.now = max(self.now, t)

    def behind(self) -> float:
        """Where a track whose last report is later than this is ahead of the clock by more than
        ``future_s``: left over from before a jump back, dropped by the service."""
        return self.now + self.config.future_s


class TickGrid:
    """Batches on a fixed grid of feed time: batch k holds the reports of [k tick_s, (k + 1) tick_s).
    :meth:`cross` says which batch boundary a report closes, so that every process that sees the same
    admitted report times (a single service, the router of several nodes) closes the same batches and
    probes at the same instants, the boundaries.

    >>> g = TickGrid(1.0)
    >>> [g.cross(t) for t in (10.2, 10.9, 10.5, 11.0, 13.7)]
    [None, None, None, 11.0, 12.0]

    Live, a feed that goes silent would hold its open batch back until the next report, for ever if none
    comes. With ``flush_after_s`` (live only; None, a replay's: never) :meth:`due` closes it by the wall
    clock instead: once ``flush_after_s`` wall seconds have passed since the moment the feed should have
    reached the boundary -- the arrival of the latest report plus the feed seconds from it to the boundary,
    at most ``tick_s`` -- with no report closing it. The batch closes at its boundary, as a report there
    would close it, but no batch is open after it: the next report opens one (never ending at or before
    that boundary), so the batches are the ones a replay of the same reports gives. A report from before
    the latest closed boundary (after a flush, or from a receiver behind the others) joins the open batch,
    as it always has, and is counted in ``late``: it is probed at the next boundary, never dropped.

    >>> g = TickGrid(1.0, flush_after_s=1.0)
    >>> g.cross(10.4, wall=100.0), g.due(101.5), g.due(101.7)     # the feed reached 11.0 at 100.6
    (None, None, 11.0)
    >>> g.cross(10.8, wall=102.0), g.end, g.late                 # late: it joins the batch [11, 12)
    (None, 12.0, 1)
    """

    def __init__(self, tick_s: float, flush_after_s: float | None = None):
        if not tick_s > 0:
            raise ValueError(f"tick_s must be positive, not {tick_s}")
        if flush_after_s is not None and not flush_after_s >= 0:
            raise ValueError(f"flush_after_s must be 0 or more (None: never), not {flush_after_s}")
        self.tick_s = float(tick_s)
        self.flush_after_s = flush_after_s
        self.end: float | None = None        # the open batch's boundary (None before the first report, after a flush)
        self.closed = -math.inf              # the latest boundary closed (-inf: none since the start or a jump)
        self.latest = -math.inf              # the latest report time seen (since the start or a jump) ...
        self.heard: float | None = None      # ... and the wall time it arrived (None: not given, a replay)
        self.late = 0                        # reports from before the latest closed boundary (kept)
        self.flushes = 0                     # batches closed by the wall clock (:meth:`due`)

    def boundary(self, t: float) -> float:
        """The end of the batch that holds feed time ``t``."""
        return (math.floor(t / self.tick_s) + 1) * self.tick_s

    def cross(self, t: float, jumped: bool = False, wall: float | None = None) -> float | None:
        """The boundary of the open batch if a report at ``t`` (arrived at wall time ``wall``, live) closes
        it (it lies at or beyond it, or the clock just jumped), else None; a late report joins the open batch."""
        if not math.isfinite(t):             # no time: its track refuses it, it closes nothing
            return None
        if jumped:                           # the feed's time starts afresh
            self.closed = self.latest = -math.inf
        if t > self.latest:
            self.latest, self.heard = t, wall
        if t < self.closed:
            self.late += 1
        if self.end is None:                 # the first report, or the first after a flush
            self.end = max(self.boundary(t), self.closed + self.tick_s)
            return None
        if t < self.end and not jumped:
            return None
        closed, self.end = self.end, self.boundary(t)
        if not jumped:
            self.closed = closed
        return closed

    def due(self, wall: float) -> float | None:
        """Live: the open batch's boundary if, at wall time ``wall``, it has waited its ``flush_after_s``
        past it with no report closing it (then it is closed: no batch is open until the next report);
        else None. Always None without ``flush_after_s`` or a report's wall time (a replay)."""
        if self.flush_after_s is None or self.end is None or self.heard is None:
            return None
        if wall - self.heard < self.end - self.latest + self.flush_after_s:
            return None
        closed, self.end = self.end, None
        self.closed = closed
        self.flushes += 1
        return closed


__all__ = ["ClockConfig", "FeedClock", "TickGrid"]
