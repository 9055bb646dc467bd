"""The nodes through a real broker: a nats-server on the loopback (a free port, a temporary store), the
router, the nodes and the alerts consumer. Four nodes write exactly one service's alerts; a node killed
mid-stream and restarted, an alerts consumer stopped and restarted, and the broker SIGKILLed and
restarted on its store, lose no alert and repeat none; ``nodes local --check`` runs a deployment of
processes as a user would.
Runs when nats-server and nats-py are installed; under ``RLSTM_REQUIRE_ALL=1`` (CI) a missing one fails
naming its package."""
import asyncio
import json
import os
import signal
import sys
import time

import nodefeed
import pytest
from nodefeed import SEAL

from rlstm_utils.core import paths
from rlstm_utils.nodes import alerts, broker, node, router
from rlstm_utils.nodes.layout import Layout
from rlstm_utils.nodes.seal import KEY_ENV
from rlstm_utils.surveillance.sink import AlertFile


def _lines(path):
    return [json.loads(line) for line in path.read_text().splitlines()]


def _instants(records):
    """Each alert's records in the order they were written: its states, in file order."""
    out = {}
    for r in records:
        out.setdefault(r["id"], []).append((r["state"], r["t"]))
    return out


async def _stored(url, stream):
    nc = await broker.connect(url, "test")
    try:
        return (await nc.jetstream().stream_info(stream)).state.messages
    finally:
        await nc.close()


def test_four_nodes_through_the_broker_write_the_alerts_of_one_service(url, tmp_path):
    layout = Layout.parse("0", "0", nodefeed.HALO)
    out = tmp_path / "alerts.jsonl"

    async def deployment():
        nodes = [node.Node(b, layout, nodefeed.service(), nodefeed.V_MAX) for b in layout.blocks()]
        sink = AlertFile(out)
        tasks = [asyncio.create_task(node.run(n, url, SEAL)) for n in nodes]
        consumer = asyncio.create_task(alerts.run(alerts.Writer(sink), url, layout.blocks(), SEAL))
        routed = await router.route(nodefeed.records(), router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M), url,
                                    SEAL)
        done = await asyncio.gather(*tasks, consumer)
        sink.close()
        return routed, done

    routed, done = asyncio.run(deployment())
    got = _lines(out)
    assert nodefeed.canon(got) == nodefeed.canon(nodefeed.single())
    assert _instants(got) == _instants(nodefeed.single())          # in the order one service wrote them
    assert done[-1]["nodes_done"] == layout.blocks() and done[-1]["written"] == len(got)
    assert "without_opening" not in done[-1]
    assert sum(d["alerts_published"] for d in done[:-1]) == len(got)
    assert asyncio.run(_stored(url, broker.REPORTS)) == routed["batches"] * 4

    async def again():                # the router's first batch sent again: the broker stores nothing new
        r = router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M)
        first = next(m for rec in nodefeed.records() for m in [r.take(rec)] if m)
        nc = await broker.connect(url, "again")
        pub = router.Publisher(nc.jetstream(), SEAL)
        await pub.send(first)
        await pub.drain()
        await nc.close()

    asyncio.run(again())
    assert asyncio.run(_stored(url, broker.REPORTS)) == routed["batches"] * 4
    with pytest.raises(broker.BrokerError, match="holds a whole input already"):     # the same deployment again
        asyncio.run(router.route(nodefeed.records(), router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M), url,
                                 SEAL))


def test_a_live_router_stores_the_batch_open_when_its_feed_went_silent(url):
    """A receiver sends the feed up to the report that would close batch 20, then says nothing: the
    heartbeats of the live feed let the router flush that batch through the broker before the idle
    connection is given up."""
    import socket
    import threading

    from rlstm_utils.core.errors import FeedLost
    from rlstm_utils.feeds import feed, sbs
    from rlstm_utils.nodes import wire

    lines, parser = nodefeed.lines(), sbs.Parser()
    probe = router.Router(Layout(), nodefeed.ORIGIN, nodefeed.GRID_M)
    cut = next(k for k, line in enumerate(lines) if (rec := parser.line(line)) and probe.take(rec) and probe.n == 20)
    end = probe.ticks.end                                # of batch 21, which the report at line ``cut`` opened
    server, quiet = socket.create_server(("127.0.0.1", 0)), threading.Event()

    def serve():
        conn, _ = server.accept()
        conn.sendall("".join(line + "\r\n" for line in lines[:cut + 1]).encode())
        quiet.wait(10)                                   # silent, never closed
        conn.close()

    threading.Thread(target=serve, daemon=True).start()
    live = router.Router(Layout(), nodefeed.ORIGIN, nodefeed.GRID_M, live=True, flush_after_s=0.2)
    records = router.live_records(feed.tcp_lines("127.0.0.1", server.getsockname()[1], timeout=0.1,
                                                 idle_timeout=2.5), live.skipped)
    try:
        with pytest.raises(FeedLost):
            asyncio.run(router.route(records, live, url, SEAL, status_every_s=0))
    finally:
        quiet.set()
        server.close()

    async def last():
        nc = await broker.connect(url, "test")
        try:
            msg = await nc.jetstream().get_last_msg(broker.REPORTS, broker.report_subject("0-0"))
            return wire.decode_batch(msg.data)
        finally:
            await nc.close()

    batch = asyncio.run(last())
    assert batch["n"] == 21 and batch["end"] == end and not batch["last"] and batch["records"]
    assert live.summary()["batches_flushed"] == 1


def _node_process(url, block, status, log):
    origin = ",".join(repr(v) for v in nodefeed.ORIGIN)
    env = {**os.environ, "PYTHONPATH": str(paths.PROJECT_ROOT), KEY_ENV: SEAL.hex()}
    return asyncio.create_subprocess_exec(
        sys.executable, "-m", "rlstm_utils.cli.nodes", "node", "--block", block, "--broker", url, "--cut-x", "0",
        "--halo", str(nodefeed.HALO), "--grid-m", str(nodefeed.GRID_M), f"--origin={origin}", "--probe", "radius",
        "--level", "0", "--status-every", "0", "--status", str(status), stderr=open(log, "ab"), env=env)


async def _caught_up(url, durable):
    """Wait until the consumer ``durable`` has acknowledged every batch there is."""
    nc = await broker.connect(url, "watch")
    js = nc.jetstream()
    try:
        while True:
            try:
                info = await js.consumer_info(broker.REPORTS, durable)
                if info.num_pending == 0 and info.num_ack_pending == 0 and info.delivered.stream_seq > 0:
                    return info.ack_floor.stream_seq
            except Exception:                    # not made yet
                pass
            await asyncio.sleep(0.05)
    finally:
        await nc.close()


@pytest.mark.heavy
def test_a_node_killed_mid_stream_and_restarted_loses_no_alert_and_repeats_none(url, tmp_path):
    """The router stops halfway (as if killed) and a new one goes on from the report that opened its last
    batch; the node of block 0-0 is SIGKILLed there and restarted, and so is the alerts consumer."""
    layout = Layout.parse("0", "", nodefeed.HALO)
    records = nodefeed.records()
    probe = router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M)
    half = next(k for k, rec in enumerate(records) if probe.take(rec) and k > len(records) // 2) + 1
    out, status, log = tmp_path / "alerts.jsonl", tmp_path / "node.json", tmp_path / "node.log"
    ref = nodefeed.single("radius")

    async def deployment():
        nc = await broker.connect(url, "router")
        js = nc.jetstream()
        await broker.ensure_streams(js)
        r, pub = router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M), router.Publisher(js, SEAL)
        for rec in records[:half]:                         # its last report opened a batch it never sends
            await pub.send(r.take(rec))
        await pub.drain()
        await nc.close()
        other = asyncio.create_task(node.run(node.Node("1-0", layout, nodefeed.service("radius"), nodefeed.V_MAX), url,
                                             SEAL))
        stop = asyncio.Event()
        sink = AlertFile(out)
        first = asyncio.create_task(alerts.run(alerts.Writer(sink), url, layout.blocks(), SEAL, stop=stop, wait_s=120))
        proc = await _node_process(url, "0-0", status, log)
        await asyncio.wait_for(_caught_up(url, "node-0-0"), 60)
        proc.send_signal(signal.SIGKILL)                   # mid-stream: half the feed is still to come
        assert await proc.wait() == -signal.SIGKILL
        await asyncio.sleep(0.3)
        stop.set()
        await first
        sink.close()
        before = _lines(out)
        again = router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M)      # a new router numbers on
        routed = await router.route(records[half - 1:], again, url, SEAL)
        assert again.n == routed["batches"] > r.n
        sink = AlertFile(out)                              # the consumer restarted too
        second = asyncio.create_task(alerts.run(alerts.Writer(sink, *alerts.read_back(out)), url, layout.blocks(), SEAL,
                                                 wait_s=120))      # the restarting node is slow, not silent
        proc = await _node_process(url, "0-0", status, log)
        assert await proc.wait() == 0
        done = await asyncio.gather(other, second)
        sink.close()
        return before, done

    before, done = asyncio.run(asyncio.wait_for(deployment(), 120))
    got = _lines(out)
    assert nodefeed.canon(got) == nodefeed.canon(ref)             # none lost, none twice
    assert "without_opening" not in done[1] and done[1]["written_early"] == 0   # it knew what was open
    owned = [layout.block_of(r["sub_airspace"]) == "0-0" for r in ref]
    assert 0 < sum(layout.block_of(r["sub_airspace"]) == "0-0" for r in before) < sum(owned)   # it died mid-way
    restarted, said = json.loads(status.read_text()), log.read_text()
    assert "restored its snapshot of batch 120" in said and "rebuilt from its stream, batches 121 to" in said
    assert restarted["batches_replayed"] > 0 and restarted["last_batch"] == done[0]["last_batch"]
    stored = asyncio.run(_stored(url, broker.ALERTS))                 # each record once, a mark per batch, 2 done
    assert stored == len(got) + 2 * (done[0]["last_batch"] - 1) + 2



class _Server:
    """A ``nats-server -js`` on ``store`` and ``port`` that the test can kill and start again on both."""

    def __init__(self, store, port=None):
        self.store, self.port, self.proc = store, port or broker.free_port(), None
        self.url = f"nats://127.0.0.1:{self.port}"

    def start(self):
        import socket
        import subprocess
        import time

        self.proc = subprocess.Popen([broker.server_path(), "-js", "-sd", str(self.store), "-a", "127.0.0.1", "-p",
                                      str(self.port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 10
        while True:
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=0.2).close()
                return self
            except OSError:
                assert self.proc.poll() is None and time.monotonic() < deadline, "nats-server did not start"
                time.sleep(0.05)

    def kill(self):
        self.proc.send_signal(signal.SIGKILL)
        assert self.proc.wait(10) == -signal.SIGKILL

    def stop(self):
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(10)


@pytest.fixture
def server(tools, tmp_path):
    s = _Server(tmp_path / "store").start()
    yield s
    s.stop()


async def _drained(url, durable, stream):
    """Wait until the consumer ``durable`` of ``stream`` has acknowledged every message there is."""
    nc = await broker.connect(url, "watch")
    js = nc.jetstream()
    try:
        while True:
            try:
                info = await js.consumer_info(stream, durable)
                if info.num_pending == 0 and info.num_ack_pending == 0 and info.delivered.stream_seq > 0:
                    return info.ack_floor.stream_seq
            except Exception:                    # not made yet
                pass
            await asyncio.sleep(0.05)
    finally:
        await nc.close()


async def _pulling(url, readers):
    """Wait until every durable consumer of ``readers`` (``(stream, name)``) has a reader pulling from it: the
    members have taken their leases and made their consumers before the feed starts."""
    nc = await broker.connect(url, "watch")
    js = nc.jetstream()
    try:
        for stream, name in readers:
            while True:
                try:
                    if (await js.consumer_info(stream, name)).num_waiting > 0:
                        break
                except Exception:                # not made yet
                    pass
                await asyncio.sleep(0.05)
    finally:
        await nc.close()


async def _kept(url, floors=False):
    """The streams' last sequences, or the durable consumers' acknowledgement floors."""
    nc = await broker.connect(url, "watch")
    js = nc.jetstream()
    try:
        if floors:
            return [await broker.ack_floor(js, d) for d in ("node-0-0", "node-1-0")] + [
                await broker.ack_floor(js, "alerts", broker.ALERTS)]
        return [(await js.stream_info(s)).state.last_seq for s in (broker.REPORTS, broker.ALERTS)]
    finally:
        await nc.close()


def _halfway(layout, records):
    probe = router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M)
    return next(k for k, rec in enumerate(records) if probe.take(rec) and k > len(records) // 2) + 1


@pytest.mark.heavy
@pytest.mark.parametrize("clients", ["restarted", "reconnecting"])
def test_the_broker_restarted_on_its_store_loses_no_alert_and_repeats_none(server, tmp_path, clients):
    """Halfway through the feed, with the nodes and the alerts consumer caught up and connected, nats-server
    is SIGKILLed and started again on the same store and port; the nodes and the consumer are either
    started again as an operator would (``restarted``) or left to reconnect on their own (``reconnecting``:
    nats-py's reconnection), and a router goes on from the report that opened its last batch. What the
    broker stored before the kill -- the reports, the alerts and marks, the durable consumers' acknowledged
    batches, the nodes' snapshots, the de-duplication ids -- must carry the deployment on: the file equals
    one service's records, none lost, none twice."""
    layout = Layout.parse("0", "", nodefeed.HALO)
    records, url = nodefeed.records(), server.url
    half = _halfway(layout, records)
    out = tmp_path / "alerts.jsonl"
    ref = nodefeed.single("radius")

    def start(sink):
        tasks = [asyncio.create_task(node.run(node.Node(b, layout, nodefeed.service("radius"), nodefeed.V_MAX), url,
                                              SEAL))
                 for b in layout.blocks()]
        return tasks + [asyncio.create_task(alerts.run(sink, url, layout.blocks(), SEAL, wait_s=120))]

    async def deployment():
        nc = await broker.connect(url, "router")
        js = nc.jetstream()
        await broker.ensure_streams(js)
        r, pub = router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M), router.Publisher(js, SEAL)
        for rec in records[:half]:                         # its last report opened a batch it never sends
            await pub.send(r.take(rec))
        await pub.drain()
        await nc.close()
        sink = AlertFile(out)
        tasks = start(alerts.Writer(sink))
        floors = [await _drained(url, f"node-{b}", broker.REPORTS) for b in layout.blocks()]
        floors.append(await _drained(url, "alerts", broker.ALERTS))
        kept = await _kept(url)
        server.kill()                                      # the clients still connected to it
        before = None
        if clients == "restarted":                         # stopped with it, as its processes would be
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            sink.close()
            before = _lines(out)
        await asyncio.to_thread(server.start)
        assert await _kept(url) == kept                    # every message stored before the kill
        restored = await _kept(url, floors=True)           # the consumers' acknowledgements of the last moments
        assert all(a <= b for a, b in zip(restored, floors))   # before a SIGKILL may be lost: delivered again
        if clients == "restarted":
            sink = AlertFile(out)
            tasks = start(alerts.Writer(sink, *alerts.read_back(out)))
        again = router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M)      # numbers on from the stream
        routed = await router.route(records[half - 1:], again, url, SEAL, status_every_s=0)
        done = await asyncio.gather(*tasks)
        sink.close()
        return r.n, before, routed, done

    sent, before, routed, done = asyncio.run(asyncio.wait_for(deployment(), 60))
    got = _lines(out)
    assert routed["batches"] > sent > 0                                        # numbered on from the stored batches
    assert before is None or 0 < len(before) < len(ref)                        # it was killed mid-way
    assert nodefeed.canon(got) == nodefeed.canon(ref)                          # none lost, none twice
    assert "without_opening" not in done[-1] and done[-1]["written_early"] == 0
    for d in done[:-1]:                                # from their snapshots (batch 120), not from the first batch
        assert d.get("batches_replayed", 0) <= sent - 120 and d["last_batch"] == routed["batches"]
    stored = asyncio.run(_stored(url, broker.ALERTS))  # each record once, a mark per batch and node, 2 done
    assert stored == len(got) + 2 * (routed["batches"] - 1) + 2


@pytest.mark.heavy
def test_the_broker_killed_under_a_running_router_loses_no_batch_and_no_alert(server, tmp_path):
    """Halfway through the feed, with batches still unacknowledged, nats-server is SIGKILLed and started again on
    its store a second later; the router keeps reading (its publisher holds what the broker did not take and
    publishes it again, oldest first, when the broker is back), the nodes and the consumer reconnect on their
    own: the file equals one service's records, none lost, none twice."""
    import threading

    layout = Layout.parse("0", "", nodefeed.HALO)
    records, url = nodefeed.records(), server.url
    half = _halfway(layout, records)
    out = tmp_path / "alerts.jsonl"
    ref = nodefeed.single("radius")

    def feed():
        for k, rec in enumerate(records):
            if k == half:
                server.kill()
                threading.Timer(1.0, server.start).start()
            yield rec

    async def deployment():
        sink = AlertFile(out)
        tasks = [asyncio.create_task(node.run(node.Node(b, layout, nodefeed.service("radius"), nodefeed.V_MAX), url,
                                              SEAL))
                 for b in layout.blocks()]
        tasks.append(asyncio.create_task(alerts.run(alerts.Writer(sink), url, layout.blocks(), SEAL, wait_s=120)))
        await _pulling(url, [(broker.REPORTS, f"node-{b}") for b in layout.blocks()] + [(broker.ALERTS, "alerts")])
        routed = await router.route(feed(), router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M), url, SEAL,
                                    status_every_s=0)
        done = await asyncio.gather(*tasks)
        sink.close()
        return routed, done

    routed, done = asyncio.run(asyncio.wait_for(deployment(), 90))
    assert routed["batches_resent"] > 0                                        # the outage was felt
    assert nodefeed.canon(_lines(out)) == nodefeed.canon(ref)                  # none lost, none twice
    assert all(d["last_batch"] == routed["batches"] for d in done[:-1])


@pytest.mark.heavy
def test_the_broker_killed_for_good_stops_the_router_after_its_give_up_time(server, caplog):
    """nats-server SIGKILLed halfway and not started again: the router stops with one BrokerError within its give-up
    time (2 s here) and a few seconds of the client's own timeouts, its publishes given up, none left unretrieved."""
    import gc
    import time

    layout = Layout.parse("0", "", nodefeed.HALO)
    records = nodefeed.records()
    half = _halfway(layout, records)

    def feed():
        for k, rec in enumerate(records):
            if k == half:
                server.kill()
            yield rec

    t0 = time.monotonic()
    with pytest.raises(broker.BrokerError, match="was not stored by the broker"):
        asyncio.run(asyncio.wait_for(router.route(feed(), router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M),
                                                  server.url, SEAL, status_every_s=0, give_up_s=2.0), 120))
    gc.collect()
    assert time.monotonic() - t0 < 20
    assert "never retrieved" not in caplog.text


@pytest.mark.heavy
@pytest.mark.slow
def test_nodes_local_starts_broker_router_nodes_and_alerts_as_a_user_would_and_checks_them(tools, tmp_path, capsys,
                                                                                          monkeypatch):
    from rlstm_utils.cli import nodes

    feed, out = tmp_path / "feed.sbs", tmp_path / "alerts.jsonl"
    feed.write_text("\n".join(nodefeed.lines()) + "\n")
    origin = ",".join(repr(v) for v in nodefeed.ORIGIN)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(paths.PROJECT_ROOT),   # its processes
                                                                 os.environ.get("PYTHONPATH")])))  # import the package
    rc = nodes.main(["local", "--replay", str(feed), "--alerts", str(out), "--nodes", "1", f"--origin={origin}",
                     "--grid-m", str(nodefeed.GRID_M), "--halo", str(nodefeed.HALO), "--probe", "radius", "--level",
                     "0", "--status-every", "0", "--check", "--status", str(tmp_path / "status")])
    said = capsys.readouterr()
    assert rc == 0, said.err[-2000:]
    n = len(nodefeed.single("radius"))
    assert f"{n} alert records from 1 node(s); one follow --tick-grid on the same replay: {n}; the same records: yes" \
        in said.out
    assert [p.name for p in (tmp_path / "status").glob("*.json")] == ["node-0-0.json"]


def _until(ready, timeout_s: float = 10.0):
    """``ready()``'s first true value within ``timeout_s`` (the page server is another process: what it is told
    arrives a moment later)."""
    deadline = time.monotonic() + timeout_s
    while not (value := ready()):
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)
    return value


def test_the_deployments_consumer_serves_the_screen_of_every_nodes_alerts(url, tmp_path):
    """``nodes alerts --web``: the page of a deployment shows every node's alerts (no tracks: the consumer sees no
    reports); an acknowledgement from it is appended to the deployment's alerts file, and a consumer restarted on
    that file skips it (sink.read_records, alerts.read_back)."""
    import http.client

    from rlstm_utils.screen import Screen, ScreenConfig
    from rlstm_utils.surveillance.sink import read_records

    layout = Layout.parse("0", "", nodefeed.HALO)
    out = tmp_path / "alerts.jsonl"
    screen = Screen(ScreenConfig(web="127.0.0.1:0", web_token="deployment-screen-token")).start()
    sink = AlertFile(out)
    writer = alerts.Writer(sink)

    async def deployment():
        tasks = [asyncio.create_task(node.run(node.Node(b, layout, nodefeed.service(), nodefeed.V_MAX), url, SEAL))
                 for b in layout.blocks()]
        tasks.append(asyncio.create_task(alerts.run(writer, url, layout.blocks(), SEAL, observe=screen.observe)))
        await router.route(nodefeed.records(), router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M), url, SEAL)
        return await asyncio.gather(*tasks)

    def call(method, path, body=None):
        c = http.client.HTTPConnection("127.0.0.1", screen.port, timeout=10)
        host = f"127.0.0.1:{screen.port}"
        c.request(method, f"/t/deployment-screen-token/{path}", body=body,
                  headers={"Host": host, "Origin": f"http://{host}", "Content-Type": "application/json"})
        r = c.getresponse()
        return r.status, r.read()

    try:
        asyncio.run(asyncio.wait_for(deployment(), 120))
        written = read_records(out)

        def served():                                          # the consumer's last snapshot, at the page server
            screen.flush(writer)
            status, body = call("GET", "data/alerts.json")
            return status == 200 and json.loads(body)["recent"] and json.loads(body)

        shown = _until(served)
        assert written and [r["id"] for r in shown["recent"]] == [r["id"] for r in written][-len(shown["recent"]):]
        assert call("POST", "ack", json.dumps({"id": written[0]["id"], "by": "supervisor"}))[0] == 202
        _until(lambda: screen.flush(writer) or screen.events["acks"])     # drained in the consumer's thread
    finally:
        screen.close()
        sink.close()
    lines = _lines(out)
    assert [r["state"] for r in lines].count("ack") == 1 and lines[-1]["by"] == "supervisor"
    assert nodefeed.canon(read_records(out)) == nodefeed.canon(nodefeed.single())     # the acks skipped
    keys, _ = alerts.read_back(out)
    assert len(keys) == len(written)
