"""The router: the ground stations' reports cut into batches on the feed-time grid and sent to the blocks
that must see them.

It applies the feed clock (:class:`rlstm_utils.surveillance.clock.FeedClock`: a report far ahead is dropped
as ``future_time`` and counted) and the batch grid (:class:`~rlstm_utils.surveillance.clock.TickGrid`)
once, for every node, exactly as one ``follow`` would. When a report closes a batch, every block gets one
message with that batch's reports for it (possibly none: the node still probes at the boundary, as one
service would). A position goes to every block whose block-plus-halo holds its cell; a velocity or
identification message (``MSG,4``, ``MSG,1``) follows its UAV's last position (before any position it is
dropped and counted as ``before_position``: one service ignores it too).

Live (``nodes router --sbs``), a batch that no report closes -- the feed went silent -- is closed by the
wall clock once it has waited ``flush_after_s`` past its boundary (:meth:`.TickGrid.due`, the same rule as
one ``follow --tick-grid``): :meth:`Router.flush`, called for every record and for every line that gives
none, the feed's heartbeat among them (:func:`live_records`). Its messages are ordinary batch messages; a
report that comes later with a time before that boundary joins the next batch (``late_for_batch``). A
replay never flushes.
"""
from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections import Counter, deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

from ..core import settings
from ..core.settings import setting
from ..core.validate import Rule
from ..feeds.sbs import Callsign, Parser, Position, Velocity
from ..surveillance.clock import ClockConfig, FeedClock, TickGrid
from ..surveillance.tracks import metres_per_degree
from . import broker, fingerprint, wire
from .layout import Layout
from .seal import Seal, SealError

log = logging.getLogger(__name__)


class Router:
    """Batches of records per block (:meth:`take`, :meth:`end`): lists of ``(block, n, payload)``."""

    def __init__(self, layout: Layout, origin: tuple[float, float], grid_m: float, tick_s: float = 1.0,
                 clock: ClockConfig | None = None, live: bool = False, skipped: Counter | None = None,
                 flush_after_s: float | None = 1.0, wall=time.perf_counter):
        self.layout, self.grid_m, self.tick_s = layout, float(grid_m), float(tick_s)
        self.lat0, self.lon0 = origin
        self.ky = float(metres_per_degree(self.lat0)[0])
        self.clock = FeedClock(clock, live=live)
        self.ticks = TickGrid(tick_s, flush_after_s if live else None)
        self.wall = wall                             # the wall clock of the live flush (:meth:`flush`)
        self.pending: dict[str, list] = {b: [] for b in layout.blocks()}
        self.seen_by: dict[str, tuple] = {}          # hex ident -> the blocks that saw its last position
        self.counts: Counter = Counter()             # records routed, copies sent, drops by reason
        self.skipped = Counter() if skipped is None else skipped   # the feed's lines its parser skipped, by kind
        self.n = 0                                   # batches closed so far

    def cell(self, lat: float, lon: float) -> str | None:
        """The cell of a position on the plane (as :meth:`.tracks.Grid.cells`), None if it has none."""
        if not (math.isfinite(lat) and math.isfinite(lon)):
            return None
        kx = 111412.84 * math.cos(math.radians(lat)) - 93.5 * math.cos(3 * math.radians(lat)) \
            + 0.118 * math.cos(5 * math.radians(lat))
        x = ((lon - self.lon0 + 180.0) % 360.0 - 180.0) * kx
        y = (lat - self.lat0) * self.ky
        return f"{math.floor(x / self.grid_m + 0.5)},{math.floor(y / self.grid_m + 0.5)}"

    def _close(self, end: float | None, last: bool = False) -> list[tuple]:
        self.n += 1
        out = [(b, self.n, wire.encode_batch(end, self.clock.now, self.n, recs, last))
               for b, recs in self.pending.items()]
        for recs in self.pending.values():
            recs.clear()
        return out

    def take(self, rec) -> list[tuple]:
        """Route one record; the batch messages it closes (none, or one per block). Live, an open batch
        past its wall-time allowance is closed first (:meth:`flush`)."""
        wall = self.wall() if self.ticks.flush_after_s is not None else None
        out = [] if wall is None else self.flush(wall)
        self.counts["records"] += 1
        if isinstance(rec, (Callsign, Velocity)):
            blocks = self.seen_by.get(rec.hex)
            if blocks is None:
                self.counts["before_position"] += 1
                return out
        elif isinstance(rec, Position):
            jumps = self.clock.jumps
            refused = self.clock.admit(rec.t)
            if refused is not None:
                self.counts[refused] += 1
                return out
            end = self.ticks.cross(rec.t, self.clock.jumps != jumps, wall)
            out += [] if end is None else self._close(end)
            self.clock.advance(rec.t)
            cell = self.cell(rec.lat, rec.lon)
            if cell is None:                     # its track refuses it (missing): it only moved the clock
                self.counts["no_position"] += 1
                return out
            blocks = self.seen_by[rec.hex] = self.layout.viewers(cell)
            self._send(rec, blocks)
            return out
        else:
            raise TypeError(f"not a record: {rec!r}")
        self._send(rec, blocks)
        return out

    def flush(self, wall: float | None = None) -> list[tuple]:
        """Live: the open batch's messages if it has waited its ``flush_after_s`` past its boundary with no
        report closing it (:meth:`.TickGrid.due`, as one ``follow --tick-grid`` does), else none. Called for
        every record and for every line that gives none (the feed's heartbeat: a second of silence)."""
        end = self.ticks.due(self.wall() if wall is None else wall)
        return [] if end is None else self._close(end)

    def _send(self, rec, blocks) -> None:
        for b in blocks:
            self.pending[b].append(rec)
        self.counts["routed"] += 1
        self.counts["copies"] += len(blocks)

    def end(self) -> list[tuple]:
        """The open batch, closed at the end of the input, marked ``last``."""
        return self._close(self.ticks.end, last=True)

    def summary(self) -> dict:
        return {"batches": self.n, **dict(self.counts), "batches_flushed": self.ticks.flushes,
                "late_for_batch": self.ticks.late, "skipped": dict(sorted(self.skipped.items())),
                "origin": [self.lat0, self.lon0], "grid_m": self.grid_m, "blocks": self.layout.blocks(),
                "halo_cells": self.layout.halo}


GIVE_UP_S = 60.0         # seconds without the broker after which the router stops (nodes router --give-up)


@dataclass(frozen=True)
class RouterConfig:
    """The router's own setting (``nodes router``'s option takes its default, range and help from here)."""

    give_up_s: float = setting(
        GIVE_UP_S, rule=Rule("float", "a number of seconds > 0 and <= 86,400", lo=0, lo_open=True, hi=86_400),
        option="--give-up", metavar="S",
        help="seconds without the broker (from the first batch it did not take) after which the router stops with "
             "exit 4 (default %(default)g)")

    def __post_init__(self):
        settings.check(self)


class Publisher:
    """Publishes batch messages, each with its de-duplication id, keeping at most ``window`` batches waiting
    for the broker's acknowledgement: the router reads no further input until the oldest is stored (its
    backpressure: a slow broker slows the router, never drops a batch).

    Each message also names the one sent before it (``Nats-Expected-Last-Msg-Id``), so the broker stores them
    in the order sent or not at all: after a lost connection it refuses a message whose predecessor it never
    got (one written to the dead socket) instead of storing it out of order. A batch the broker did not
    acknowledge is published again, with every batch sent after it, oldest first, every half second until
    the broker takes them; its de-duplication drops the copies of those it had (within the streams'
    10-minute window, :data:`.broker.DUPLICATE_WINDOW_S`, longer than ``retry_s``). After ``retry_s``
    seconds without the broker (counted from the first batch it did not take), or a refusal of another kind,
    it is an error naming the block."""

    def __init__(self, js, seal: Seal, window: int = 32, retry_s: float = 60.0, headers: dict | None = None):
        self.js, self.seal, self.window, self.retry_s = js, seal, window, retry_s
        self.headers = dict(headers or {})       # on every message (the router's layout, .fingerprint)
        self.waiting: deque = deque()            # ((block, n), payload, the id before it, future), oldest first
        self.last_id: str | None = None          # the id of the latest message sent (None: none yet)
        self.resent = 0

    def _publish(self, b: str, n: int, payload: bytes, before: str | None):
        headers = {**self.headers, "Nats-Msg-Id": self.seal.msg_id(f"{b}/{n}"),
                   **({"Nats-Expected-Last-Msg-Id": before} if before else {})}
        subject = broker.report_subject(b)
        return asyncio.ensure_future(self.js.publish(subject, payload, headers=self.seal.headers(subject, payload,
                                                                                                   headers)))

    async def send(self, messages: list[tuple]) -> None:
        for b, n, payload in messages:
            self.waiting.append(((b, n), payload, self.last_id, self._publish(b, n, payload, self.last_id)))
            self.last_id = self.seal.msg_id(f"{b}/{n}")
        while len(self.waiting) > self.window * max(1, len(messages)):
            await self._oldest()

    async def _oldest(self) -> None:
        deadline = None
        while True:
            (b, n), _, _, fut = self.waiting[0]
            try:
                if deadline is None:
                    await fut
                else:                                # waiting on the broker: no longer than the give-up time
                    await asyncio.wait_for(fut, max(0.1, deadline - time.monotonic()))
                self.waiting.popleft()
                return
            except Exception as exc:             # the broker's refusal or a lost connection
                now = time.monotonic()
                if not _lost(exc) or (deadline is not None and now >= deadline):
                    raise broker.BrokerError(f"batch {n} for block {b} was not stored by the broker: "
                                             f"{type(exc).__name__}: {exc}") from None
                if deadline is None:
                    deadline = now + self.retry_s
                    log.warning("router: batch %d for block %s not acknowledged (%s): publishing it and the %d "
                                "after it again until the broker takes them (for %.0f s at most)", n, b,
                                type(exc).__name__, len(self.waiting) - 1, self.retry_s)
                await asyncio.sleep(0.5)
                again = deque()
                for key, payload, before, f in self.waiting:
                    if f.done() and not f.cancelled() and f.exception() is None:
                        again.append((key, payload, before, f))          # stored and acknowledged
                        continue
                    f.cancel()
                    again.append((key, payload, before, self._publish(*key, payload, before)))
                    self.resent += 1
                self.waiting = again

    async def drain(self) -> None:
        while self.waiting:
            await self._oldest()

    def abandon(self) -> None:
        """Give up every batch still waiting (the broker is gone): cancelled, their errors taken."""
        for *_, f in self.waiting:
            if not f.done():
                f.cancel()
            elif not f.cancelled():
                f.exception()                    # taken: no "exception was never retrieved" at exit
        self.waiting.clear()


def _lost(exc: BaseException) -> bool:
    """Whether ``exc`` says the broker was not reached (worth publishing again), not that it refused."""
    from nats import errors

    if getattr(exc, "err_code", None) == 10070:  # "wrong last msg ID": an earlier message was not stored
        return True
    return isinstance(exc, (TimeoutError, asyncio.TimeoutError, OSError, errors.TimeoutError,
                            errors.ConnectionClosedError, errors.ConnectionReconnectingError, errors.NoRespondersError,
                            errors.NoServersError, errors.OutboundBufferLimitError, errors.StaleConnectionError))


async def resume(js, router: Router, seal: Seal) -> float | None:
    """Number ``router``'s batches on from the last one the stream holds (a router restarted on a live feed);
    the boundary of that batch (None: the stream holds none). A stream whose last batch was the end of an
    input is an error: that deployment is over (give the broker a fresh store, or purge the streams)."""
    from nats.js.errors import NotFoundError

    subject = broker.report_subject(router.layout.blocks()[0])
    try:
        msg = await js.get_last_msg(broker.REPORTS, subject)
    except NotFoundError:
        return None
    try:
        seal.check(subject, msg.data, msg.headers)
    except SealError as exc:
        raise broker.BrokerError(f"the broker's stream {broker.REPORTS} ends with a batch this deployment did not "
                                 f"write ({exc}): start the broker on a fresh store or purge its streams") from None
    last = wire.decode_batch(msg.data)
    if last["last"]:
        raise broker.BrokerError(f"the broker's stream {broker.REPORTS} holds a whole input already (its last batch, "
                                 f"{last['n']}, ended it): start the broker on a fresh store or purge its streams")
    router.n = last["n"]
    log.info("router: the stream holds batches 1 to %d (to feed time %s): numbering on from there", last["n"],
             last["end"])
    return last["end"]


def live_records(lines: Iterable, skipped: Counter | None = None, zone: str | None = None) -> Iterator:
    """The records of a live feed's lines (:func:`.feed.tcp_lines`) for :func:`route`: None for each line
    that gives none -- the feed's heartbeat (every second of silence) or a line skipped and counted in
    ``skipped`` -- so that a silent feed still lets the router flush (:meth:`Router.flush`)."""
    return map(Parser(skipped, zone).line, lines)


async def route(records: Iterable, router: Router, url: str, seal: Seal, creds: dict | None = None,
                status_every_s: float = 10.0, give_up_s: float = RouterConfig.give_up_s) -> dict:
    """Run ``router`` over ``records`` against the broker at ``url``; its summary at the end of the input.
    A None among ``records`` is a moment with no record (a live feed's heartbeat, a line skipped): the
    router's chance to flush a batch that waited too long (:meth:`Router.flush`) and the event loop's to
    take the broker's acknowledgements (:func:`live_records`). A router restarted on a live feed numbers on
    from the stream's last batch (:func:`resume`); a feed that starts before that batch's boundary (the same
    recording again) is refused. The broker away for ``give_up_s`` seconds is a BrokerError."""
    nc = await broker.connect(url, "router", **(creds or {}))
    try:
        js = nc.jetstream()
        await broker.ensure_streams(js)
        after = await resume(js, router, seal)
        layout = fingerprint.layout_settings(router.layout, (router.lat0, router.lon0), router.grid_m, router.tick_s)
        pub = Publisher(js, seal, retry_s=give_up_s, headers={fingerprint.LAYOUT: fingerprint.header(layout)})
        t0 = last = time.perf_counter()
        try:
            for rec in records:
                if rec is None:
                    out = router.flush()
                    if not out:
                        await asyncio.sleep(0)    # the reading blocks the loop: let it run between lines
                        continue
                else:
                    out = router.take(rec)
                if out and after is not None:
                    end = wire.decode_batch(out[0][2])["end"]
                    if end <= after:
                        raise broker.BrokerError(f"this feed's first batch ends at feed time {end}, not after the "
                                                 f"stream's last batch ({after}): the same recording again? Start "
                                                 "the broker on a fresh store or purge its streams")
                    after = None
                if out:
                    await pub.send(out)
                    now = time.perf_counter()
                    if status_every_s and now - last >= status_every_s:
                        last = now
                        log.info("router: %s", router.summary())
            await pub.send(router.end())
            await pub.drain()
        except broker.BrokerError:            # the broker gone: nothing more can be stored
            pub.abandon()
            raise
        except BaseException:                 # a feed lost, a signal: what was sent is stored before we go
            with contextlib.suppress(Exception):
                await pub.drain()
            pub.abandon()
            log.info("router stopped: %s (its open batch, %d reports, not sent)", router.summary(),
                     sum(map(len, router.pending.values())))
            raise
        summary = {**router.summary(), "batches_resent": pub.resent, "wall_s": round(time.perf_counter() - t0, 3)}
        log.info("router finished: %s", summary)
        return summary
    finally:
        await nc.close()


__all__ = ["GIVE_UP_S", "Publisher", "Router", "RouterConfig", "live_records", "resume", "route"]
