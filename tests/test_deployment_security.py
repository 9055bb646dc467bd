"""Nothing read from the broker runs code or forges an alert: every message and snapshot carries the
deployment's seal (an HMAC under its key) and what does not verify is refused in one line, counted and
skipped; ``nodes local``'s broker takes only its own run's token."""
import asyncio
import json
import os
import pickle

import nodefeed
import pytest
from nodefeed import SEAL

from rlstm_utils.core.errors import ConfigError
from rlstm_utils.nodes import alerts, broker, node, router, wire
from rlstm_utils.nodes.layout import Layout
from rlstm_utils.nodes.seal import KEY_ENV, Seal, SealError
from rlstm_utils.surveillance.sink import AlertFile

FORGED = {"t": "2026-01-01T00:00:10.000Z", "a": "AAAAAA", "b": "BBBBBB", "sub_airspace": "0,0", "probability": 0.99,
          "time_to_conflict_s": 5.0, "predicted_horizontal_m": 1.0, "predicted_vertical_m": 0.0, "predictor": "kf",
          "state": "new", "id": "AAAAAA-BBBBBB-2026-01-01T00:00:10.000Z", "schema": 1}


def test_a_seal_binds_the_subject_the_headers_and_the_payload():
    h = SEAL.headers("rlstm.alerts.records", b"{}", {"Nats-Msg-Id": "x", "Rlstm-Batch-End": "1.0"})
    SEAL.check("rlstm.alerts.records", b"{}", h)
    for subject, data, headers in (("rlstm.alerts.done", b"{}", h), ("rlstm.alerts.records", b"{ }", h),
                                   ("rlstm.alerts.records", b"{}", {**h, "Rlstm-Batch-End": "2.0"}),
                                   ("rlstm.alerts.records", b"{}", {"Nats-Msg-Id": "x"})):
        with pytest.raises(SealError):
            SEAL.check(subject, data, headers)
    with pytest.raises(SealError, match="does not verify"):
        Seal(b"another key of thirty-two bytes!").check("rlstm.alerts.records", b"{}", h)


def test_the_key_is_required_readable_by_its_owner_only_and_hex(tmp_path, monkeypatch):
    monkeypatch.delenv(KEY_ENV, raising=False)
    with pytest.raises(ConfigError, match="no deployment key"):
        Seal.load()
    monkeypatch.setenv(KEY_ENV, "not hex")
    with pytest.raises(ConfigError, match=f"{KEY_ENV}: not hex digits"):
        Seal.load()
    key = tmp_path / "key"
    key.write_text(SEAL.hex())
    key.chmod(0o644)
    with pytest.raises(ConfigError, match="readable by others"):
        Seal.load(key)
    key.chmod(0o600)
    assert Seal.load(key).hex() == SEAL.hex()
    with pytest.raises(ConfigError, match="at least 16"):
        Seal(b"short")


async def _publish(url, subject, data, headers=None):
    nc = await broker.connect(url, "intruder")
    try:
        js = nc.jetstream()
        await broker.ensure_streams(js)
        await js.publish(subject, data, headers=headers)
    finally:
        await nc.close()


def test_forged_alert_records_and_done_marks_are_refused_by_the_consumer(url, tmp_path):
    """Before the deployment runs, an intruder on the broker publishes an alert record (probability 0.99), a
    done mark for every block, a record sealed under another key, and garbage: none is written, none ends
    the consumer early, each is counted."""
    layout = Layout.parse("0", "0", nodefeed.HALO)
    out = tmp_path / "alerts.jsonl"
    other = Seal(b"an intruder's key, not the one!!")

    async def deployment():
        data = json.dumps(FORGED).encode()
        headers = {"Nats-Msg-Id": wire.alert_key(FORGED), "Rlstm-Batch-End": "0.0"}
        await _publish(url, broker.ALERT_SUBJECT, data, headers)
        headers2 = {**headers, "Nats-Msg-Id": "another id"}
        await _publish(url, broker.ALERT_SUBJECT, data, other.headers(broker.ALERT_SUBJECT, data, headers2))
        for b in layout.blocks():
            await _publish(url, broker.DONE_SUBJECT, f"{b} end".encode(), {"Nats-Msg-Id": f"done/{b}"})
        await _publish(url, broker.ALERT_SUBJECT, b"\x00not json", SEAL.headers(broker.ALERT_SUBJECT, b"\x00not json"))
        sink = AlertFile(out)
        tasks = [asyncio.create_task(node.run(node.Node(b, layout, nodefeed.service(), nodefeed.V_MAX), url, SEAL))
                 for b in layout.blocks()]
        consumer = asyncio.create_task(alerts.run(alerts.Writer(sink), url, layout.blocks(), SEAL))
        await router.route(nodefeed.records(), router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M), url, SEAL)
        done = await asyncio.gather(*tasks, consumer)
        sink.close()
        return done[-1]

    summary = asyncio.run(asyncio.wait_for(deployment(), 90))
    got = [json.loads(line) for line in out.read_text().splitlines()]
    assert FORGED["id"] not in {r["id"] for r in got}
    assert nodefeed.canon(got) == nodefeed.canon(nodefeed.single())      # every real alert, nothing else
    assert summary["refused"] == 2 + len(layout.blocks()) and summary["undecodable"] == 1


class _Payload:
    def __reduce__(self):
        return (open, (os.environ["RLSTM_TEST_MARK"], "w"))


def test_a_crafted_snapshot_is_never_unpickled_and_a_forged_batch_is_skipped(url, tmp_path, monkeypatch):
    """An intruder publishes an unsealed batch on a node's subject before the feed starts, and later
    overwrites the node's snapshot with a pickle that runs code when loaded: the node skips the batch, the
    restarted node refuses the snapshot (rebuilding from its stream), runs nothing, and the deployment ends
    with one service's alerts."""
    from nats.js.api import ObjectMeta

    mark = tmp_path / "pwned"
    monkeypatch.setenv("RLSTM_TEST_MARK", str(mark))
    layout = Layout()
    records = nodefeed.records()
    probe = router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M)          # the cut at a batch boundary
    half = next(k for k, rec in enumerate(records) if probe.take(rec) and k > len(records) // 2) + 1

    async def deployment():
        first = node.Node("0-0", layout, nodefeed.service("radius"), nodefeed.V_MAX)
        r = router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M)
        nc = await broker.connect(url, "router")
        js = nc.jetstream()
        await broker.ensure_streams(js)
        garbage = wire.encode_batch(1e12, 1e12, 10**6, [])
        await js.publish(broker.report_subject("0-0"), garbage, headers={"Nats-Msg-Id": "forged"})
        pub = router.Publisher(js, SEAL)
        for rec in records[:half]:
            await pub.send(r.take(rec))
        await pub.drain()
        stop = asyncio.Event()
        task = asyncio.create_task(node.run(first, url, SEAL, stop=stop, snapshot_every=5))
        while first.counts["snapshots"] < 2:
            await asyncio.sleep(0.05)
        stop.set()
        await task
        store = await broker.snapshots(js)
        evil = pickle.dumps({"block": "0-0", "n": 1, "service": _Payload()})
        await store.put("node-0-0", evil, meta=ObjectMeta(headers={"Stream-Seq": ["1"]}))
        await nc.close()
        again = node.Node("0-0", layout, nodefeed.service("radius"), nodefeed.V_MAX)
        sink = AlertFile(tmp_path / "alerts.jsonl")
        tasks = [asyncio.create_task(node.run(again, url, SEAL)),
                 asyncio.create_task(alerts.run(alerts.Writer(sink), url, layout.blocks(), SEAL))]
        rest = router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M)
        await router.route(records[half - 1:], rest, url, SEAL)
        await asyncio.gather(*tasks)
        sink.close()
        return first, again

    first, again = asyncio.run(asyncio.wait_for(deployment(), 120))
    assert not mark.exists()                                          # the payload never ran
    assert first.counts["batches_refused"] == 1
    assert again.counts["snapshot_refused"] == 1 and again.counts["batches_refused"] == 1    # replayed, skipped
    got = [json.loads(line) for line in (tmp_path / "alerts.jsonl").read_text().splitlines()]
    assert nodefeed.canon(got) == nodefeed.canon(nodefeed.single("radius"))


def test_nodes_local_broker_takes_only_its_own_token(tools):
    async def connect(url, **creds):
        nc = await broker.connect(url, "probe", **creds)
        await nc.close()

    with broker.local_server(token="this-runs-token") as url:
        asyncio.run(connect(url, token="this-runs-token"))
        for creds in ({}, {"token": "a-guess"}):
            with pytest.raises(broker.BrokerError, match="refused this process's credentials"):
                asyncio.run(connect(url, **creds))


@pytest.mark.parametrize("alerts, message", [("-", "nodes local --alerts -: the alerts consumer is a process"),
                                             ("feed", "is also --replay: it would be overwritten")])
def test_nodes_local_refuses_an_alerts_output_that_would_lose_them(tmp_path, capsys, alerts, message):
    from rlstm_utils.cli import nodes

    feed = tmp_path / "feed.sbs"
    feed.write_text("\n".join(nodefeed.lines()[:10]) + "\n")
    before = feed.read_bytes()
    out = feed if alerts == "feed" else alerts
    assert nodes.main(["local", "--replay", str(feed), "--alerts", str(out), "--origin=36,120"]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert feed.read_bytes() == before


@pytest.mark.heavy
def test_nodes_local_gives_each_role_a_credential_that_writes_only_what_the_role_writes(tools):
    """A node's credential cannot publish a report batch, the consumer's neither reports nor alerts, nobody purges
    a stream; each role still writes its own subject."""
    from nats.errors import NoRespondersError
    from nats.errors import TimeoutError as NatsTimeout

    users = {role: f"{role}-secret" for role in broker.ROLE_DENY}

    async def publish(url, role, subject):
        nc = await broker.connect(url, "probe", user=role, password=users[role])
        try:
            js = nc.jetstream()
            await broker.ensure_streams(js)
            try:
                await js.publish(subject, b"x", timeout=2)
                return "stored"
            except (NatsTimeout, NoRespondersError, TimeoutError):
                return "refused"
        finally:
            await nc.close()

    async def purge(url, role):
        nc = await broker.connect(url, "probe", user=role, password=users[role])
        try:
            await nc.jetstream().purge_stream(broker.REPORTS)
            return "purged"
        except Exception:
            return "refused"
        finally:
            await nc.close()

    with broker.local_server(users=users) as url:
        got = {(role, subject): asyncio.run(publish(url, role, subject)) for role in users
               for subject in ("rlstm.reports.0-0", broker.ALERT_SUBJECT)}
        purged = {role: asyncio.run(purge(url, role)) for role in users}
        with pytest.raises(broker.BrokerError, match="refused this process's credentials"):
            asyncio.run(broker.connect(url, "probe", user="node", password="a-guess"))
    assert got == {("router", "rlstm.reports.0-0"): "stored", ("router", broker.ALERT_SUBJECT): "refused",
                   ("node", "rlstm.reports.0-0"): "refused", ("node", broker.ALERT_SUBJECT): "stored",
                   ("alerts", "rlstm.reports.0-0"): "refused", ("alerts", broker.ALERT_SUBJECT): "refused"}
    assert purged == {role: "refused" for role in users}
