"""The alerts consumer: the nodes' alert records, written as ``follow --alerts`` writes them.

One durable consumer (``alerts``) reads ``RLSTM_ALERTS`` and hands each record to a sink
(:class:`rlstm_utils.surveillance.sink.AlertFile`: appended whole and flushed, one writer) **in the order of
the probing instants that raised them**, as one ``follow`` writes them: each record travels with its
batch's boundary (the header ``Rlstm-Batch-End``), after each batch every node says how far it got
(``progress``), and a record is written once every node has got past its instant (the slowest node's
progress is the watermark; within one instant, by alert id and state). So an alert handed over from one node to a node
that runs ahead never shows its update before its opening. Delivery is at least once: a record is
acknowledged only once written, and written only if its key (:func:`.wire.alert_key`: id, state, time)
was not written before -- the keys of the file's last lines are read back at start (:func:`read_back`),
so a consumer restarted between writing a record and acknowledging it does not write it twice. An update
or closing of an alert that never opened in the file is written, counted and warned about. It ends when every node
has said it reached the end of the input (or at ``stop``).
"""
from __future__ import annotations

import asyncio
import heapq
import json
import logging
import math
import time
from collections import Counter, deque
from pathlib import Path

from ..core.errors import ConfigError
from . import broker, fingerprint, wire
from .seal import Seal, SealError

log = logging.getLogger(__name__)
REMEMBER = 1_000_000        # keys kept for de-duplication


class Writer:
    """Writes each record once to ``sink`` (``write_record``); ``counts``: written, duplicates, and records of an
    alert that never opened in the file (``without_opening``: an alert that travelled further than the halo
    while open reached a node that did not see it open -- warned about once, docs/scale.md)."""

    def __init__(self, sink, seen=(), opened=()):
        self.sink = sink
        self.order: deque = deque(seen, maxlen=REMEMBER)
        self.seen = set(self.order)
        self.opened = set(opened)                  # alerts open in the file
        self.counts: Counter = Counter()
        self.taken: deque = deque(maxlen=1000)     # the latest records written (for the operator's screen)

    def take(self, record: dict) -> bool:
        key = wire.alert_key(record)
        if key in self.seen:
            self.counts["duplicates"] += 1
            return False
        if len(self.order) == self.order.maxlen:
            self.seen.discard(self.order[0])
        self.order.append(key)
        self.seen.add(key)
        self._check(record)
        self.sink.write_record(record)
        self.taken.append(record)
        self.counts["written"] += 1
        return True

    def _check(self, record: dict) -> None:
        if record["state"] == "new":
            self.opened.add(record["id"])
            return
        if record["id"] not in self.opened:
            if not self.counts["without_opening"]:
                log.warning("alerts: %s record of alert %s, which never opened here: it stayed open while its pair "
                            "travelled further than the halo (give the nodes a wider --halo); counted as "
                            "without_opening", record["state"], record["id"])
            self.counts["without_opening"] += 1
        if record["state"] == "closed":
            self.opened.discard(record["id"])


def read_back(path: Path | None, last: int = REMEMBER) -> tuple[list[str], set]:
    """The keys of the last ``last`` alert records of a file and the alerts open at its end (none if it
    does not exist): what a restarted consumer must not write again, and what it may update."""
    from ..surveillance.conflicts import ACK

    keys: deque = deque(maxlen=last)
    opened: set = set()
    if path is None or not Path(path).is_file():
        return [], opened
    with open(path, encoding="utf-8") as f:
        for line in f:
            try:
                record = json.loads(line)
                if record.get("state") == ACK:         # an operator's event, not the probe's (sink.read_records)
                    continue
                keys.append(wire.alert_key(record))
            except (ValueError, KeyError, TypeError, AttributeError):
                continue                           # not a record of ours: nothing to de-duplicate against
            if record["state"] == "new":
                opened.add(record["id"])
            elif record["state"] == "closed":
                opened.discard(record["id"])
    return list(keys), opened


RANK = {"new": 0, "update": 1, "closed": 2}


class Order:
    """Holds records until every node of ``blocks`` has got past the instant that raised them; :meth:`ready`
    releases them. A node that says nothing for ``wait_s`` wall seconds (stopped, cut off) holds nothing back
    longer: the records waiting that long go out, counted as ``written_early`` and with one warning naming the
    nodes behind (their records may then come out of order)."""

    def __init__(self, blocks, wait_s: float = 10.0):
        self.progress = {b: -math.inf for b in blocks}
        self.wait_s = wait_s
        self.held: list = []
        self.k = 0
        self.early = 0
        self.warned: set = set()

    def hold(self, record: dict, end: float, msg=None, wall: float = 0.0) -> None:
        """``record``, raised at the probing instant ``end`` (feed seconds), received at ``wall`` seconds."""
        self.k += 1
        heapq.heappush(self.held, (end, record["id"], RANK.get(record["state"], 3), self.k, wall, record, msg))

    def reached(self, block: str, t: float) -> None:
        if block not in self.progress:
            raise ValueError(f"progress from block {block!r}, which is not in this layout ({sorted(self.progress)})")
        self.progress[block] = max(self.progress[block], t)

    def ready(self, wall: float = 0.0) -> list[tuple]:
        """(record, message) pairs whose instant every node has reached (or that waited ``wait_s`` by ``wall``),
        in the order of their instants."""
        mark = min(self.progress.values())
        waited = max((h[0] for h in self.held if wall - h[4] >= self.wait_s), default=-math.inf)
        if waited > mark:
            behind = sorted(b for b, t in self.progress.items() if t < waited)
            if set(behind) - self.warned:
                log.warning("alerts: nodes %s are behind feed time %s by more than %.0f s: writing the alerts of "
                            "the others without waiting for them (theirs may come out of order)", behind,
                            waited, self.wait_s)
                self.warned.update(behind)
        out = []
        while self.held and self.held[0][0] <= max(mark, waited):
            end, *_, record, msg = heapq.heappop(self.held)
            self.early += end > mark
            out.append((record, msg))
        return out


async def run(writer: Writer, url: str, blocks, seal: Seal, creds: dict | None = None,
              stop: asyncio.Event | None = None, wait_s: float = 10.0, layout: dict | None = None,
              observe=None) -> dict:
    """Write the alert records of the nodes of ``blocks`` from the broker in the order of their instants,
    waiting ``wait_s`` wall seconds at most for a silent node (:class:`Order`), until every one of them is
    done (or ``stop``); the counts. A message without this deployment's ``seal``, or one that cannot be read,
    is logged, counted (``refused``, ``undecodable``), acknowledged and skipped. A node whose settings differ
    from ``layout`` (:func:`.fingerprint.layout_settings`) or from the first node heard is a ConfigError naming
    them. ``observe(writer)`` is called after each fetch (the operator's screen, :mod:`rlstm_utils.screen`)."""
    nc = await broker.connect(url, "alerts", **(creds or {}))
    lease = None
    try:
        js = nc.jetstream()
        await broker.ensure_streams(js)
        lease = await broker.Lease.take(js, "alerts", "alerts consumer")
        floor = await broker.ack_floor(js, "alerts", broker.ALERTS)
        sub = await broker.durable(js, "rlstm.alerts.>", "alerts", floor + 1, broker.ALERTS, max_pending=-1)
        order, done, first, checked = Order(blocks, wait_s), set(), None, set()
        for block in await _done_before(js, floor, seal) & set(order.progress):
            order.reached(block, math.inf)
            done.add(block)
        if done:
            log.info("alerts: nodes %s finished before this consumer started (their done marks were read by an "
                     "earlier run)", sorted(done))
        while len(done) < len(order.progress) and not (stop is not None and stop.is_set()):
            try:
                msgs = await sub.fetch(256, timeout=1)
            except TimeoutError:
                msgs = []                             # nothing new: records may still have waited long enough
            for msg in msgs:
                try:
                    seal.check(msg.subject, msg.data, msg.headers)
                    first = _same_settings(msg.headers, layout, first, checked)
                    if msg.subject == broker.ALERT_SUBJECT:
                        order.hold(_record(msg.data), float(msg.headers["Rlstm-Batch-End"]), msg, time.monotonic())
                        continue
                    block, _, t = msg.data.decode().partition(" ")
                    if msg.subject == broker.DONE_SUBJECT:
                        order.reached(block, math.inf)
                        done.add(block)
                    else:
                        order.reached(block, float(t))
                except ConfigError:
                    raise
                except (SealError, ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
                    kind = "refused" if isinstance(exc, SealError) else "undecodable"
                    writer.counts[kind] += 1
                    log.warning("alerts: message %s on %s skipped: %s", msg.metadata.sequence.stream, msg.subject,
                                exc if isinstance(exc, SealError) else f"{type(exc).__name__}: {exc}")
                await msg.ack()                       # a mark: read again after a restart from the floor
            for record, msg in order.ready(time.monotonic()):
                writer.take(record)
                await msg.ack()
            if observe is not None:
                observe(writer)
        summary = {**dict(writer.counts), "written_early": order.early, "held": len(order.held),
                   "nodes_done": sorted(done)}
        log.info("alerts consumer finished: %s", summary)
        return summary
    finally:
        if lease is not None:
            await lease.release()
        await nc.close()


async def _done_before(js, floor: int, seal: Seal) -> set:
    """The blocks whose done mark lies at or below the consumer's acknowledgement ``floor``: an earlier run of the
    consumer read them (and every record before them), so a consumer restarted after the deployment ended has
    nothing left to wait for from those nodes."""
    if floor < 1:
        return set()
    sub = await js.pull_subscribe(broker.DONE_SUBJECT, stream=broker.ALERTS,
                                  config=broker.consumer_config(None, ack=False))
    out = set()
    try:
        while True:
            try:
                msgs = await sub.fetch(256, timeout=1)
            except TimeoutError:
                return out
            for msg in msgs:
                if msg.metadata.sequence.stream > floor:
                    return out
                try:
                    seal.check(msg.subject, msg.data, msg.headers)
                except SealError:
                    continue                          # counted when the durable delivers it, if ever
                out.add(msg.data.decode().partition(" ")[0])
    finally:
        await sub.unsubscribe()


def _same_settings(headers: dict | None, layout: dict | None, first: tuple | None, checked: set) -> tuple | None:
    """Check a node's settings header against the consumer's ``layout`` and the first node heard (``(block,
    settings)``, returned: the first one heard, if this is it); ``checked``: the headers found the same already
    (each node sends one header on every message)."""
    text = (headers or {}).get(fingerprint.SETTINGS)
    block = (headers or {}).get("Rlstm-Block", "?")
    if text is None or (block, text) in checked:
        return first
    who = f"node {block}"
    if layout is not None:
        fingerprint.check(layout, headers, fingerprint.SETTINGS, who, "layout")
    if first is None:
        first = (who, json.loads(text))
    else:
        fingerprint.check(first[1], headers, fingerprint.SETTINGS, f"{who} (against {first[0]})", "service")
    checked.add((block, text))
    return first


def _record(data: bytes) -> dict:
    record = json.loads(data)
    if not isinstance(record, dict) or not {"id", "state", "t"} <= record.keys():
        raise ValueError("not an alert record")
    return record


__all__ = ["Order", "Writer", "read_back", "run"]
