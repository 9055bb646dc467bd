"""Hostile starts of a multi-node deployment: a bad option, output or broker is one line and its exit code at
once (before any work), a second reader of one block or of the alerts is refused instead of splitting the
messages, and an alerts consumer restarted after the deployment ended ends too."""
import asyncio
import json

import nodefeed
import pytest
from nodefeed import SEAL

from rlstm_utils.cli import main
from rlstm_utils.core.errors import ConfigError
from rlstm_utils.nodes import alerts, broker, fingerprint, node, router
from rlstm_utils.nodes.layout import Layout
from rlstm_utils.nodes.seal import KEY_ENV
from rlstm_utils.surveillance.sink import AlertFile

ORIGIN = "--origin=36.0,120.0"


@pytest.fixture
def keyed(monkeypatch):
    monkeypatch.setenv(KEY_ENV, SEAL.hex())


def _one_line(capsys, code, want, argv):
    assert main(argv) == code
    err = capsys.readouterr().err.strip()
    assert want in err, err
    assert "Traceback" not in err and len(err.splitlines()) == 1, err


@pytest.mark.parametrize("broker_url, want", [
    ("ftp://127.0.0.1:4222", "--broker ftp://127.0.0.1:4222: the scheme must be one of nats://, tls://"),
    ("nats://127.0.0.1:notaport", "--broker nats://127.0.0.1:notaport: the port must be a number from 1 to 65535"),
    ("nats://:4222", "--broker nats://:4222: no host"),
])
@pytest.mark.parametrize("role", [["node", "--block", "0-0"], ["alerts", "--alerts", "-"],
                                  ["router", "--sbs", "127.0.0.1:30003"]])
def test_a_bad_broker_url_is_one_line_naming_it(keyed, capsys, role, broker_url, want):
    _one_line(capsys, 2, want, ["nodes", *role, ORIGIN, "--broker", broker_url])


def test_a_missing_certificate_authority_is_one_line(keyed, capsys, tmp_path):
    _one_line(capsys, 2, f"--tls-ca {tmp_path / 'ca.pem'}: no such file",
              ["nodes", "node", "--block", "0-0", ORIGIN, "--broker", "tls://127.0.0.1:4222", "--token", "t",
               "--tls-ca", str(tmp_path / "ca.pem")])


def test_a_node_status_that_cannot_be_written_is_refused_before_the_run(keyed, capsys, tmp_path):
    """The broker here is down: the status is checked first, not after the whole run."""
    _one_line(capsys, 2, "--status", ["nodes", "node", "--block", "0-0", ORIGIN, "--status", str(tmp_path),
                                      "--broker", f"nats://127.0.0.1:{broker.free_port()}"])


@pytest.mark.heavy
def test_a_broker_that_is_not_there_is_one_line_and_exit_4(keyed, capsys):
    _one_line(capsys, 4, "cannot connect", ["nodes", "node", "--block", "0-0", ORIGIN,
                                            "--broker", f"nats://127.0.0.1:{broker.free_port()}"])


def test_a_router_with_a_bad_time_zone_is_refused_as_follow_refuses_it(keyed, capsys):
    with pytest.raises(SystemExit) as exc:                     # argparse's refusal, as for follow --sbs-tz
        main(["nodes", "router", "--sbs", "127.0.0.1:30003", "--sbs-tz", "Mars/Olympus", ORIGIN])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "expected a time zone such as UTC or Europe/Paris, not 'Mars/Olympus'" in err and "Traceback" not in err


def test_a_router_whose_receiver_is_not_there_is_one_line_and_exit_4(keyed, capsys, url):
    _one_line(capsys, 4, "feed 127.0.0.1:1", ["nodes", "router", "--sbs", "127.0.0.1:1", ORIGIN, "--broker", url])


def test_a_broker_lost_for_good_is_one_line_and_exit_4():
    from nats.errors import ConnectionClosedError

    from rlstm_utils.cli.nodes import _broker_run

    async def lost():
        raise ConnectionClosedError

    with pytest.raises(broker.BrokerError, match="broker nats://x:1: the connection was lost"):
        _broker_run(lost(), "nats://x:1")


async def _deployment(url, tmp_path, layout, extra_node=None, extra_consumer=False):
    """The nodes of ``layout`` (and ``extra_node``, a second node of one of its blocks) and the alerts consumer
    (and a second one) on the routed feed; the consumers' results (a summary or the exception)."""
    sinks = [AlertFile(tmp_path / f"alerts{i}.jsonl") for i in range(1 + extra_consumer)]
    nodes = [node.Node(b, layout, nodefeed.service(), nodefeed.V_MAX) for b in layout.blocks()]
    tasks = [asyncio.create_task(node.run(n, url, SEAL)) for n in nodes]
    mine = fingerprint.layout_settings(layout, nodefeed.ORIGIN, nodefeed.GRID_M, 1.0)
    consumers = []
    for s in sinks:
        consumers.append(asyncio.create_task(alerts.run(alerts.Writer(s), url, layout.blocks(), SEAL, layout=mine)))
        await asyncio.sleep(4)               # the first one is pulling when the second comes
    if extra_node is not None:
        await asyncio.sleep(2)
        tasks.append(asyncio.create_task(node.run(node.Node(extra_node, layout, nodefeed.service(), nodefeed.V_MAX),
                                                  url, SEAL)))
    await router.route(nodefeed.records(), router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M), url, SEAL)
    done = await asyncio.gather(*tasks, *consumers, return_exceptions=True)
    for s in sinks:
        s.close()
    return done


@pytest.mark.heavy
def test_a_second_alerts_consumer_is_refused_not_given_half_the_records(url, tmp_path):
    layout = Layout.parse("0", "", nodefeed.HALO)
    *_, first, second = asyncio.run(asyncio.wait_for(_deployment(url, tmp_path, layout, extra_consumer=True), 120))
    assert isinstance(first, dict) and first["nodes_done"] == layout.blocks()
    assert isinstance(second, ConfigError) and "another alerts consumer is running" in str(second)
    assert (tmp_path / "alerts1.jsonl").read_text() == ""


@pytest.mark.heavy
def test_a_second_node_of_one_block_is_refused(url, tmp_path):
    layout = Layout.parse("0", "", nodefeed.HALO)
    results = asyncio.run(asyncio.wait_for(_deployment(url, tmp_path, layout, extra_node="0-0"), 120))
    refused = [r for r in results if isinstance(r, ConfigError)]
    assert len(refused) == 1 and "another node of block 0-0 is running" in str(refused[0])
    one = nodefeed.single("probability")
    assert sorted(json.loads(line)["id"] for line in (tmp_path / "alerts0.jsonl").read_text().splitlines()) == \
        sorted(r["id"] for r in one)


@pytest.mark.heavy
def test_an_alerts_consumer_restarted_after_the_deployment_ended_ends_too(url, tmp_path):
    layout = Layout.parse("0", "", nodefeed.HALO)
    asyncio.run(asyncio.wait_for(_deployment(url, tmp_path, layout), 120))
    before = (tmp_path / "alerts0.jsonl").read_text()
    sink = AlertFile(tmp_path / "alerts0.jsonl")
    mine = fingerprint.layout_settings(layout, nodefeed.ORIGIN, nodefeed.GRID_M, 1.0)
    again = asyncio.run(asyncio.wait_for(alerts.run(alerts.Writer(sink, *alerts.read_back(tmp_path / "alerts0.jsonl")),
                                                    url, layout.blocks(), SEAL, layout=mine), 30))
    sink.close()
    assert again["nodes_done"] == layout.blocks() and (tmp_path / "alerts0.jsonl").read_text() == before


@pytest.mark.parametrize("row", [["p", "AB12CD", "x", 36.0, 120.0, 100.0], ["p", "AB12CD", 1.0, 36.0, 120.0],
                                 ["v", "AB12CD", 1.0, "fast", 0.0, 0.0], ["c", 7, 1.0, "CALL"], ["q", "AB12CD", 1.0]])
def test_a_batch_whose_record_is_not_of_its_type_is_undecodable_not_fatal(row):
    """A sealed batch a node cannot use is skipped as undecodable (node._batch), never handed to the service."""
    from rlstm_utils.nodes import wire

    data = json.dumps({"end": 2.0, "clock": 2.0, "n": 1, "last": False, "records": [row]}).encode()
    with pytest.raises(ValueError, match="not a batch message"):
        wire.decode_batch(data)
    from rlstm_utils.feeds.sbs import Callsign, Position, Velocity

    fine = [Position("AB12CD", 1.0, 36.0, 120.0, 100.0), Velocity("AB12CD", 1.0, 20.0, 90.0, float("nan")),
            Callsign("AB12CD", 1.0, "CALL")]
    back = wire.decode_batch(wire.encode_batch(2.0, 2.0, 1, fine))["records"]
    assert back[0] == fine[0] and back[2] == fine[2] and back[1][:4] == fine[1][:4]


def test_nodes_local_refuses_a_status_folder_that_is_a_file_before_starting_anything(capsys, tmp_path):
    feed = tmp_path / "feed.sbs"
    feed.write_text("\n".join(nodefeed.lines()[:10]) + "\n")
    taken = tmp_path / "status"
    taken.write_text("someone's file")
    _one_line(capsys, 2, "--status", ["nodes", "local", "--replay", str(feed), "--alerts", str(tmp_path / "a.jsonl"),
                                      "--status", str(taken), ORIGIN])
    assert taken.read_text() == "someone's file" and not (tmp_path / "a.jsonl").exists()
