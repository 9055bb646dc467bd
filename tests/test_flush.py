"""Live, a batch on the feed-time grid that no report closes (the feed went silent) is closed by the wall
clock, in one rule (``TickGrid.due``) for one ``follow --tick-grid`` and for the router of ``nodes``; a replay
never is. The wall clock is a fake one here: the feed is "received" at its own pace, without sleeping."""
import random
import types

import nodefeed
import pytest

from rlstm_utils.feeds.sbs import Position
from rlstm_utils.nodes import wire
from rlstm_utils.nodes.layout import Layout
from rlstm_utils.nodes.node import Node
from rlstm_utils.nodes.router import Router
from rlstm_utils.surveillance import service as service_module
from rlstm_utils.surveillance.clock import TickGrid

W0 = 5000.0          # the fake wall clock when the first report arrives


class Wall:
    """A wall clock that moves only when told; as ``time.perf_counter`` for the service, ``wall`` for the router."""

    def __init__(self):
        self.now = W0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def wall(monkeypatch):
    w = Wall()
    monkeypatch.setattr(service_module, "time", types.SimpleNamespace(perf_counter=w))
    return w


def received(records, jitter_s: float = 0.0, seed: int = 0):
    """``records`` as a receiver delivers them: (wall time, record) at the feed's own pace, each up to
    ``jitter_s`` late, and (wall time, None) for the heartbeat of every second without data (as
    ``feed.tcp_lines``)."""
    rng, t0, last = random.Random(seed), records[0].t, W0
    for rec in records:
        at = max(last, W0 + rec.t - t0 + jitter_s * rng.random())
        while at - last >= 1.0:
            last += 1.0
            yield last, None
        last = at
        yield at, rec


def first_alert():
    """Where the replay raises its first alert: the index of the report that closes that batch, the
    batch's boundary, the records that batch emitted, and the router's messages for it."""
    recs, svc, router = nodefeed.records(), nodefeed.service(), Router(Layout(), nodefeed.ORIGIN, nodefeed.GRID_M)
    for k, rec in enumerate(recs):
        out, emitted = router.take(rec), svc.step(rec)
        if any(r["state"] == "new" for r in emitted):
            return k, svc.probed_at, emitted, out
    raise AssertionError("the feed raises no alert")


def test_a_silent_live_feed_gets_its_open_batch_probed_and_alerted_after_the_allowance(wall):
    k, end, ref, _ = first_alert()
    prefix = nodefeed.records()[:k]                    # the feed goes silent just before its batch closes
    svc, waits = nodefeed.service(live=True), nodefeed.service(live=True, flush_after_s=None)
    for at, rec in received(prefix):
        wall.now = at
        for s in (svc, waits):
            assert not any(r["state"] == "new" for r in s.step(b"" if rec is None else rec))
    last = [r for r in prefix if isinstance(r, Position)][-1]
    due = wall.now + (end - last.t) + 1.0              # when the feed reached the boundary, plus 1 s
    wall.now = due - 0.01
    assert svc.step(b"") == [] and svc.grid.end == end
    wall.now = due + 0.5                               # the next heartbeat
    assert svc.step(b"") == ref                        # what a report at the boundary would have raised
    assert svc.probed_at == end and svc.summary()["batches_flushed"] >= 1 and svc.grid.end is None
    wall.now += 100.0
    assert svc.step(b"") == [] and waits.step(b"") == []   # once only; without the flush, never
    assert waits.grid.end == end


def test_the_router_flushes_the_same_batch_messages_a_report_at_the_boundary_would_close(wall):
    k, end, _, ref = first_alert()
    router = Router(Layout.parse("0", "", nodefeed.HALO), nodefeed.ORIGIN, nodefeed.GRID_M, live=True, wall=wall)
    replay = Router(Layout.parse("0", "", nodefeed.HALO), nodefeed.ORIGIN, nodefeed.GRID_M)
    for rec in nodefeed.records()[:k + 1]:
        expect = replay.take(rec)
    sent = []
    for at, rec in received(nodefeed.records()[:k]):
        wall.now = at
        sent += router.take(rec) if rec is not None else router.flush()
    last = [r for r in nodefeed.records()[:k] if isinstance(r, Position)][-1]
    wall.now += (end - last.t) + 0.99
    assert router.flush() == []
    wall.now += 0.5
    out = router.flush()
    assert [(b, n) for b, n, _ in out] == [("0-0", router.n), ("1-0", router.n)]   # to every block
    assert out == expect and wire.decode_batch(out[0][2])["end"] == end            # bit for bit
    assert len(ref) == 1 and router.summary()["batches_flushed"] >= 1 and router.flush() == []


def test_a_live_feed_at_its_own_pace_gives_the_replays_alerts_its_gaps_flushed(wall):
    svc = nodefeed.service(live=True)
    for at, rec in received(nodefeed.records(), jitter_s=0.5, seed=7):   # latency below the 1 s allowance
        wall.now = at
        svc.step(b"" if rec is None else rec)
    svc.finish()
    s = svc.summary()
    assert nodefeed.canon(svc.alerts.written) == nodefeed.canon(nodefeed.single())
    assert s["batches_flushed"] > 0 and s["late_for_batch"] == 0       # the feed's gaps of 2 to 5 s


def test_a_replay_never_flushes_however_slowly_it_runs(wall):
    svc = nodefeed.service()
    layout = Layout.parse("0", "", nodefeed.HALO)
    router, fast = Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M, wall=wall), []
    slow = Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M)
    sent = []
    for rec in nodefeed.records():
        wall.now += 60.0                              # a minute of silence before every report
        assert svc.step(b"") == [] and router.flush() == []
        svc.step(rec)
        sent += router.take(rec)
        fast += slow.take(rec)
    svc.finish()
    assert nodefeed.canon(svc.alerts.written) == nodefeed.canon(nodefeed.single())
    assert svc.summary()["batches_flushed"] == 0 and router.summary()["batches_flushed"] == 0
    assert sent == fast


def test_a_report_late_for_a_flushed_batch_joins_the_next_one_in_the_service_and_the_router_alike(wall):
    k, end, _, _ = first_alert()
    recs = nodefeed.records()
    after = next(r for r in recs[k:] if isinstance(r, Position))
    late = Position(after.hex, end - 0.05, after.lat, after.lon, after.alt)   # a slower receiver's report
    head = list(received(recs[:k]))
    silent = head[-1][0] + 3.0                        # the feed is silent past the allowance ...
    tail = [(at - W0 + silent + 0.5, rec) for at, rec in received(recs[k:])]
    feed = [*head, (silent, None), (silent + 0.1, late), *tail]   # ... then a slower receiver's report comes
    svc = nodefeed.service(live=True)
    layout = Layout()
    router = Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M, live=True, wall=wall)
    node = Node("0-0", layout, nodefeed.service(), v_max=nodefeed.V_MAX)
    messages = []
    for at, rec in feed:
        wall.now = at
        if rec is None:
            svc.step(b"")
            messages += router.flush()
        else:
            svc.step(rec)
            messages += router.take(rec)
        if at == silent:
            assert svc.grid.end is None and svc.probed_at == end and router.ticks.end is None
            assert wire.decode_batch(messages[-1][2])["end"] == end
        if rec is late:
            assert svc.grid.end == end + 1.0 and svc.summary()["late_for_batch"] == 1   # kept, for the next batch
            assert router.ticks.end == end + 1.0 and router.summary()["late_for_batch"] == 1
    svc.finish()
    messages += router.end()
    out = []
    for _, _, payload in messages:
        out += node.take(wire.decode_batch(payload))
    batches = [wire.decode_batch(p) for _, _, p in messages]
    nxt = next(b for b in batches if b["end"] is not None and b["end"] > end)
    assert nxt["end"] == end + 1.0 and late in nxt["records"]        # probed at the next boundary, not lost
    assert not any(late in b["records"] for b in batches if b["end"] is not None and b["end"] <= end)
    assert nodefeed.canon(out) == nodefeed.canon(svc.alerts.written) and out


def test_the_grid_rule_itself():
    g = TickGrid(1.0, flush_after_s=1.0)
    assert g.due(1e9) is None                          # nothing open
    assert g.cross(10.2, wall=100.0) is None and g.cross(10.9, wall=100.7) is None
    assert g.due(101.79) is None and g.due(101.81) == 11.0 and g.end is None and g.flushes == 1
    assert g.cross(12.5, wall=103.0) is None and g.end == 13.0 and g.late == 0   # as a replay: [12, 13)
    assert g.cross(13.0, wall=103.4) == 13.0                                     # closed by a report as ever
    assert TickGrid(1.0).cross(10.2, wall=100.0) is None
    g = TickGrid(1.0)
    g.cross(10.2, wall=100.0)
    assert g.due(1e9) is None                          # no allowance: never (a replay's grid)
    with pytest.raises(ValueError, match="flush_after_s"):
        TickGrid(1.0, flush_after_s=-1.0)
