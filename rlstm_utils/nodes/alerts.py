"""The alerts consumer: the nodes' alert records, written as ``follow --alerts`` writes them.

One durable consumer (``alerts``) reads ``RLSTM_ALERTS`` in the order the broker stored the records and
hands each to a sink (:class:`rlstm_utils.surveillance.sink.AlertFile`: appended whole and flushed, one
writer). Delivery is at least once, so a record is written only if its key (:func:`.wire.alert_key`: id,
state, time) was not written before: the keys of the file's last lines are read back at start, so a
consumer restarted between writing a record and acknowledging it does not write it twice. It ends when
every expected node has said it reached the end of the input (or at ``stop``).
"""
from __future__ import annotations

import asyncio
import json
import logging
from collections import Counter, deque
from pathlib import Path

from . import broker, wire

log = logging.getLogger(__name__)
REMEMBER = 1_000_000        # keys kept for de-duplication


class Writer:
    """Writes each record once to ``sink`` (``write_record``); ``counts``: written, duplicates."""

    def __init__(self, sink, seen=()):
        self.sink = sink
        self.order: deque = deque(seen, maxlen=REMEMBER)
        self.seen = set(self.order)
        self.counts: Counter = Counter()

    def take(self, record: dict) -> bool:
        key = wire.alert_key(record)
        if key in self.seen:
            self.counts["duplicates"] += 1
            return False
        if len(self.order) == self.order.maxlen:
            self.seen.discard(self.order[0])
        self.order.append(key)
        self.seen.add(key)
        self.sink.write_record(record)
        self.counts["written"] += 1
        return True


def written_keys(path: Path | None, last: int = REMEMBER) -> list[str]:
    """The keys of the last ``last`` alert records of a file (none if it does not exist)."""
    if path is None or not Path(path).is_file():
        return []
    keys: deque = deque(maxlen=last)
    with open(path, encoding="utf-8") as f:
        for line in f:
            try:
                keys.append(wire.alert_key(json.loads(line)))
            except (ValueError, KeyError, TypeError):
                continue                           # not a record of ours: nothing to de-duplicate against
    return list(keys)


async def run(writer: Writer, url: str, nodes: int, creds: dict | None = None,
              stop: asyncio.Event | None = None) -> dict:
    """Write the alert records from the broker until ``nodes`` nodes are done (or ``stop``); the counts."""
    nc = await broker.connect(url, "alerts", **(creds or {}))
    try:
        js = nc.jetstream()
        await broker.ensure_streams(js)
        floor = await broker.ack_floor(js, "alerts", broker.ALERTS)
        sub = await broker.durable(js, "rlstm.alerts.>", "alerts", floor + 1, broker.ALERTS)
        done: set = set()
        while len(done) < nodes and not (stop is not None and stop.is_set()):
            try:
                msgs = await sub.fetch(256, timeout=1)
            except TimeoutError:
                continue
            for msg in msgs:
                if msg.subject == broker.DONE_SUBJECT:
                    done.add(msg.data.decode())
                else:
                    writer.take(json.loads(msg.data))
                await msg.ack()
        summary = {**dict(writer.counts), "nodes_done": sorted(done)}
        log.info("alerts consumer finished: %s", summary)
        return summary
    finally:
        await nc.close()


__all__ = ["Writer", "run", "written_keys"]
