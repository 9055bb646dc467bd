"""A node: the surveillance service on one block and its halo, publishing the alerts it owns.

Each batch message from the router (:mod:`.router`) goes whole into the node's
:class:`~rlstm_utils.surveillance.service.Service` (:meth:`~.service.Service.add_batch`), which probes at
the batch's boundary on the shared plane. The service keeps the alert book of every pair it sees; a
record leaves the node only if the node owns it: the cell of the pair's midpoint (the record's
``sub_airspace``) lies in the node's block. A pair near a block edge is therefore seen by both nodes,
which keep the same book for it (the same reports, the same instants), and each of its records is
published by exactly one of them: the alert is handed over when its midpoint crosses the edge.

Restart (:func:`run`): the node's durable consumer on the broker remembers the last batch whose alerts
were stored (a batch is acknowledged only after its alerts are). Every ``snapshot_every`` batches the node
stores its service's whole state (tracks, predictions, alert book, feed clock) in the broker's object
store. A restarted node loads its latest snapshot and replays its subject from the batch after it up to
the acknowledged one, publishing nothing (without a snapshot: from the stream's first message), then goes
on from the next batch; a batch delivered twice is skipped by its number. The state it resumes with is the
one it had, so its alerts are those it would have raised.
"""
from __future__ import annotations

import asyncio
import logging
import pickle
import time
from collections import Counter, deque
from dataclasses import dataclass

import numpy as np

from ..core import settings
from ..core.errors import ConfigError
from ..core.settings import setting
from ..core.validate import Rule
from ..surveillance.service import Service
from . import broker, fingerprint, wire
from .layout import Layout
from .seal import Seal, SealError

log = logging.getLogger(__name__)


class Node:
    """The service of block ``block``; :meth:`take` one batch message, get the alert records it owns.
    ``v_max``: the largest speed the halo was sized for (a track faster is counted and warned about once)."""

    def __init__(self, block: str, layout: Layout, service: Service, v_max: float | None = None):
        self.block, self.layout, self.service = layout.check(block), layout, service
        self.v_max = v_max
        if not service.config.tick_grid:
            raise ValueError("a node's service needs tick_grid=True (batches closed by the router)")
        if service.tracks.grid.origin is None:
            raise ValueError("a node needs the shared plane's origin (follow --origin)")
        service.alerts.out = self                  # the alert book writes every record here
        self.outbox: list[dict] = []
        self.counts: Counter = Counter()           # batches, records published / not owned / muted, gaps
        self.n = 0                                 # the last batch taken
        self.muted = False                         # replaying: rebuild the state, publish nothing
        self.ended = False
        self.fast: set[str] = set()
        grid, config = service.tracks.grid, service.config
        self.layout_settings = fingerprint.layout_settings(layout, grid.origin, config.tracks.grid_m, config.tick_s)
        self.layout_checked: str | None = None      # the router's layout header last found the same

    def write_record(self, record: dict) -> None:
        if self.layout.block_of(record["sub_airspace"]) != self.block:
            self.counts["alerts_not_owned"] += 1
        elif self.muted:
            self.counts["alerts_replayed"] += 1
        else:
            self.outbox.append(record)

    def take(self, batch: dict) -> list[dict]:
        """One decoded batch message; the alert records this node publishes for it."""
        n = batch["n"]
        if n <= self.n:
            self.counts["batches_repeated"] += 1   # delivered again (at least once): already taken
            return []
        if n != self.n + 1:
            self.counts["batches_missing"] += n - self.n - 1
            log.error("node %s: batches %d to %d never arrived (the stream lost them): its alerts may differ "
                      "from one service's until its tracks refill", self.block, self.n + 1, n - 1)
        self.n = n
        self.counts["batches"] += 1
        svc = self.service
        if batch["end"] is not None:
            svc.add_batch(batch["records"], batch["end"], batch["clock"])
        if batch["last"]:
            svc.close(svc.probed_at)
            self.ended = True
        self._speeds()
        out, self.outbox = self.outbox, []
        self.counts["alerts_published"] += len(out)
        return out

    def _speeds(self) -> None:
        if self.v_max is None:
            return
        tr = self.service.tracks
        for s in np.flatnonzero(tr.own_speed > self.v_max):
            ident = tr.hex_of[s]
            if ident is not None and ident not in self.fast:
                if not self.fast:
                    log.warning("node %s: %s flies %.0f m/s, faster than the %.0f m/s its halo was sized for: "
                                "its alerts near the block edge may differ from one service's (counted as "
                                "too_fast)", self.block, ident, tr.own_speed[s], self.v_max)
                self.fast.add(ident)
                self.counts["too_fast"] += 1

    def snapshot(self) -> bytes:
        """The node's state between two batches, as bytes (:meth:`restore` takes them back)."""
        svc = self.service
        kept = svc.alerts.out, svc.alerts.written, svc.latency, svc.batch_latency
        svc.alerts.out, svc.alerts.written = None, deque(maxlen=kept[1].maxlen)     # the recent records and the
        svc.latency, svc.batch_latency = deque(maxlen=kept[2].maxlen), deque(maxlen=kept[3].maxlen)  # latencies
        try:                                                                         # are not state
            return pickle.dumps({"block": self.block, "n": self.n, "service": svc}, protocol=5)
        finally:
            svc.alerts.out, svc.alerts.written, svc.latency, svc.batch_latency = kept

    def restore(self, data: bytes) -> None:
        """Take the state of a :meth:`snapshot` of this block's node, made with the same service settings
        (else a ValueError saying which differ: the node would go on with the old ones)."""
        state = pickle.loads(data)
        if state["block"] != self.block:
            raise ValueError(f"a snapshot of block {state['block']}, not {self.block}")
        old, new = fingerprint.parts(state["service"]), fingerprint.parts(self.service)
        if old != new:
            differ = sorted(k for k in new if old.get(k) != new[k])
            raise ValueError(f"node {self.block}'s snapshot was made with other service settings "
                             f"({', '.join(differ)}): start it with the options it had, or delete its snapshot "
                             "(and replay the whole stream)")
        self.n, self.service = state["n"], state["service"]
        self.service.alerts.out = self
        self.service.started = time.perf_counter()
        self.counts["restored_at_batch"] = self.n

    def summary(self) -> dict:
        return {"block": self.block, "last_batch": self.n, **dict(self.counts), "service": self.service.summary()}


def _snapshot_name(block: str, seq: int) -> str:
    return f"snapshot/node-{block}/{seq}"


def _batch(msg, seal: Seal, node: Node) -> dict | None:
    """The batch of a report message; None for one that is not sealed by this deployment or cannot be decoded
    (logged, counted, acknowledged by the caller and skipped: a poison message never stops a node)."""
    try:
        seal.check(msg.subject, msg.data, msg.headers)
        batch = wire.decode_batch(msg.data)
    except (SealError, ValueError) as exc:
        kind = "refused" if isinstance(exc, SealError) else "undecodable"
        node.counts[f"batches_{kind}"] += 1
        log.warning("node %s: batch message %s skipped: %s", node.block, msg.metadata.sequence.stream, exc)
        return None
    text = (msg.headers or {}).get(fingerprint.LAYOUT)
    if text != node.layout_checked:                   # the same header every batch: checked once
        fingerprint.check(node.layout_settings, msg.headers, fingerprint.LAYOUT, "the router", "layout")  # exit 2
        node.layout_checked = text
    return batch


async def _restore(js, node: Node, seal: Seal) -> int:
    """Load the node's latest snapshot if there is one and its seal verifies (else it is refused in one line,
    never unpickled, and the node rebuilds from its stream); the stream sequence of its batch (0: none)."""
    from nats.js.errors import ObjectNotFoundError

    store = await broker.snapshots(js)
    try:
        got = await store.get(f"node-{node.block}")
    except ObjectNotFoundError:
        return 0
    headers = got.info.headers or {}
    try:
        seq = int((headers.get("Stream-Seq") or ["0"])[0])
        seal.check(_snapshot_name(node.block, seq), got.data, headers)
    except (SealError, ValueError) as exc:
        node.counts["snapshot_refused"] += 1
        log.error("node %s: its snapshot in the broker is refused (%s): rebuilding from the stream instead",
                  node.block, exc)
        return 0
    try:
        node.restore(got.data)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    log.info("node %s: restored its snapshot of batch %d", node.block, node.n)
    return seq


async def _snapshot(js, node: Node, seq: int, seal: Seal) -> None:
    from nats.js.api import ObjectMeta

    store = await broker.snapshots(js)
    data = node.snapshot()
    headers = {k: [v] for k, v in seal.headers(_snapshot_name(node.block, seq), data).items()}
    await store.put(f"node-{node.block}", data, meta=ObjectMeta(headers={"Stream-Seq": [str(seq)], **headers}))
    node.counts["snapshots"] += 1


async def _replay(js, node: Node, after: int, upto: int, seal: Seal) -> None:
    """Take the node's batches after stream sequence ``after`` up to ``upto`` again, publishing nothing."""
    sub = await js.pull_subscribe(broker.report_subject(node.block), stream=broker.REPORTS,
                                  config=broker.consumer_config(None, ack=False, start=after + 1))
    node.muted = True
    first = node.n
    try:
        seq = after
        while seq < upto:
            for msg in await sub.fetch(256, timeout=5):
                seq = msg.metadata.sequence.stream
                if seq <= upto and (batch := _batch(msg, seal, node)) is not None:
                    node.take(batch)
                    node.counts["batches_replayed"] += 1
    finally:
        node.muted = False
        await sub.unsubscribe()
    log.info("node %s: rebuilt from its stream, batches %d to %d replayed", node.block, first + 1, node.n)


@dataclass(frozen=True)
class NodeConfig:
    """A node's own setting (``nodes node``'s option takes its default, range and help from here)."""

    snapshot_every: int = setting(
        60, rule=Rule("int", "an integer number of batches >= 0 (0: never)", lo=0), option="--snapshot-every",
        metavar="BATCHES",
        help="store the node's state in the broker every this many batches, so that a restart replays only the "
             "batches since (default 60; 0: never, a restart replays the whole stream)")

    def __post_init__(self):
        settings.check(self)


async def run(node: Node, url: str, seal: Seal, creds: dict | None = None, stop: asyncio.Event | None = None,
              fetch: int = 64, snapshot_every: int = NodeConfig.snapshot_every) -> dict:
    """Serve ``node`` from the broker until the router's last batch (or ``stop``), storing a snapshot every
    ``snapshot_every`` batches (0: never); its summary. What it reads must carry ``seal``'s seal; what it
    writes carries it."""
    nc = await broker.connect(url, f"node-{node.block}", **(creds or {}))
    t0 = time.perf_counter()
    lease = None
    try:
        js = nc.jetstream()
        await broker.ensure_streams(js)
        durable = f"node-{node.block}"
        lease = await broker.Lease.take(js, durable, f"node of block {node.block}")
        floor = await broker.ack_floor(js, durable)
        if floor:
            start = await _restore(js, node, seal) if snapshot_every else 0
            if start < floor:
                await _replay(js, node, start, floor, seal)
        sub = await broker.durable(js, broker.report_subject(node.block), durable, floor + 1)
        own = {fingerprint.SETTINGS: fingerprint.header(fingerprint.service_settings(node)), "Rlstm-Block": node.block}
        while not node.ended and not (stop is not None and stop.is_set()):
            try:
                msgs = await sub.fetch(fetch, timeout=1)
            except TimeoutError:
                continue
            for msg in msgs:
                batch = _batch(msg, seal, node)
                if batch is None:
                    await msg.ack()
                    continue
                for rec in node.take(batch):
                    headers = {"Nats-Msg-Id": seal.msg_id(wire.alert_key(rec)),
                               "Rlstm-Batch-End": repr(node.service.probed_at)}
                    await _publish(js, seal, broker.ALERT_SUBJECT, wire.encode_alert(rec), {**own, **headers})
                if batch["end"] is not None and not node.ended:      # how far this node got: the alerts
                    await _publish(js, seal, broker.PROGRESS_SUBJECT, f"{node.block} {batch['end']!r}".encode(),
                                   {**own, "Nats-Msg-Id": seal.msg_id(f"progress/{node.block}/{batch['n']}")})
                await msg.ack()                      # after its alerts are stored: at least once
                if snapshot_every and node.n % snapshot_every == 0 and not node.ended:
                    await _snapshot(js, node, msg.metadata.sequence.stream, seal)
        if node.ended:
            await _publish(js, seal, broker.DONE_SUBJECT, f"{node.block} end".encode(),
                           {**own, "Nats-Msg-Id": seal.msg_id(f"done/{node.block}")})
        summary = {**node.summary(), "wall_s": round(time.perf_counter() - t0, 3)}
        log.info("node %s finished: %s", node.block, {k: v for k, v in summary.items() if k != "service"})
        return summary
    finally:
        if lease is not None:
            await lease.release()
        await nc.close()


PUBLISH_GIVE_UP_S = 60.0     # a node waits this long for a broker that went away (restarted) before it stops


async def _publish(js, seal: Seal, subject: str, data: bytes, headers: dict, give_up_s: float = PUBLISH_GIVE_UP_S):
    """Publish and wait for the broker's acknowledgement; while the broker is away (restarted, its store being
    recovered: no acknowledgement within the client's timeout) try again, every message carrying its
    ``Nats-Msg-Id`` so that the broker stores it once; after ``give_up_s`` the last error is raised."""
    import nats.errors

    deadline, wait = time.monotonic() + give_up_s, 0.2
    while True:
        try:
            return await js.publish(subject, data, headers=seal.headers(subject, data, headers))
        except (TimeoutError, nats.errors.Error) as exc:     # timeouts, no responders, reconnecting
            if "Nats-Msg-Id" not in headers or time.monotonic() + wait > deadline:
                raise
            log.warning("node: %s not acknowledged (%s): publishing it again in %.1f s", subject,
                        type(exc).__name__, wait)
            await asyncio.sleep(wait)
            wait = min(2 * wait, 2.0)


__all__ = ["Node", "NodeConfig", "run"]
