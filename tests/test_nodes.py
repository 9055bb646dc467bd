"""Several nodes alert exactly as one service: the layout and its halo, the router's batches, the nodes'
ownership of pairs and their handover, without a broker (tests/test_broker.py runs the same through one)."""
import logging
from collections import defaultdict

import nodefeed
import pytest

from rlstm_utils.feeds.sbs import Callsign, Position, Velocity
from rlstm_utils.nodes import wire
from rlstm_utils.nodes.layout import Layout, halo_cells, halo_m
from rlstm_utils.nodes.node import Node
from rlstm_utils.nodes.router import Router
from rlstm_utils.surveillance.clock import TickGrid


def test_cells_have_one_owner_and_the_halo_reaches_the_neighbours():
    lay = Layout.parse("0,10", "0", halo=2)
    assert lay.blocks() == ["0-0", "0-1", "1-0", "1-1", "2-0", "2-1"]
    assert [lay.block_of(c) for c in ("-1,-1", "0,0", "9,-50", "10,3", "1000,-1000")] == \
        ["0-0", "1-1", "1-0", "2-1", "2-0"]
    assert lay.viewers("-3,5") == ("0-1",)                    # 3 cells from the edge: its owner only
    assert lay.viewers("-2,5") == ("0-1", "1-1")              # 2 cells: the neighbour's halo too
    assert set(lay.viewers("0,0")) == {"0-0", "0-1", "1-0", "1-1"}
    with pytest.raises(ValueError, match="no block '3-0'"):
        lay.check("3-0")
    with pytest.raises(ValueError, match="--cut-x"):
        Layout.parse("a")


def test_the_halo_follows_from_the_look_ahead_the_window_and_the_largest_speed():
    width = halo_m(30.0, 10.0, 15, 3.0, 40.0, radius_m=500.0, min_h_m=50.0)
    assert width == 40.0 * (30 + 10 + 45) + 500 + 25
    assert halo_cells(width, 2000.0) == 2 and halo_cells(width, 1000.0) == 4 and halo_cells(4000.0, 2000.0) == 2
    with pytest.raises(ValueError, match="positive"):
        halo_m(30.0, 10.0, 15, 3.0, 0.0)


def test_a_batch_message_carries_its_records_bit_for_bit():
    recs = [Position("ABC123", 1.1 + 2e-16, 36.123456789012345, 120.1, 97.53), Callsign("ABC123", 2.0, "UAV1"),
            Velocity("ABC123", 3.0, 14.2, 271.0, float("nan"))]
    back = wire.decode_batch(wire.encode_batch(4.0, 3.5, 7, recs, last=True))
    assert back["end"] == 4.0 and back["n"] == 7 and back["last"] and back["clock"] == 3.5
    assert back["records"][:2] == recs[:2] and isinstance(back["records"][2], Velocity)
    assert back["records"][2][:4] == recs[2][:4]
    with pytest.raises(ValueError, match="not a batch message"):
        wire.decode_batch(b'{"end": 1}')


def test_batches_lie_on_the_feed_time_grid():
    g = TickGrid(2.0)
    assert [g.cross(t) for t in (11.0, 11.9, 12.0, 12.5, 11.5, 19.0, float("nan"), 19.5)] == \
        [None, None, 12.0, None, None, 14.0, None, None]
    assert g.cross(3.0, jumped=True) == 20.0 and g.end == 4.0          # a jump back closes the batch too


@pytest.mark.parametrize("cuts", [("", ""), ("0", "")], ids=["1 node", "2 nodes"])
def test_nodes_raise_exactly_the_alerts_of_one_service(cuts):
    ref = nodefeed.single()
    assert sum(r["state"] == "new" for r in ref) >= 4
    layout = Layout.parse(*cuts, halo=nodefeed.HALO)
    out, nodes = nodefeed.in_process(layout)
    assert nodefeed.canon(out) == nodefeed.canon(ref)
    if len(nodes) > 1:
        # an encounter on the edge: both nodes keep its alert, the one owning its midpoint publishes each record
        assert all(n.counts["alerts_not_owned"] > 0 and n.counts["alerts_published"] > 0 for n in nodes.values())
        owners = defaultdict(set)
        for r in ref:
            owners[r["id"]].add(layout.block_of(r["sub_airspace"]))
        assert any(len(o) == 2 for o in owners.values()), "no alert handed over from one block to the other"
        router, seen = Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M), defaultdict(set)
        for p in nodefeed.records():
            if isinstance(p, Position):
                seen[p.hex].add(layout.block_of(router.cell(p.lat, p.lon)))
        assert sum(len(b) > 1 for b in seen.values()) >= 3, "too few tracks cross from one block to another"
        assert all(n.counts["batches"] == nodes["0-0"].counts["batches"] for n in nodes.values())


def test_a_node_made_again_from_its_snapshot_goes_on_as_if_nothing_happened():
    out, nodes = nodefeed.in_process(Layout.parse("0", "", halo=nodefeed.HALO), restart=("0-0", 120))
    assert nodes["0-0"].counts["restored_at_batch"] == 120
    assert nodefeed.canon(out) == nodefeed.canon(nodefeed.single())
    with pytest.raises(ValueError, match="a snapshot of block 0-0, not 1-0"):
        nodes["1-0"].restore(nodes["0-0"].snapshot())
    other = Node("0-0", Layout.parse("0", "", nodefeed.HALO), nodefeed.service("radius"))
    with pytest.raises(ValueError, match=r"made with other service settings \(config\)"):
        other.restore(nodes["0-0"].snapshot())


@pytest.mark.parametrize("cuts", [pytest.param(("", ""), id="1 node"),     # 2 nodes: the motion models' test
                                  pytest.param(("0", "0"), id="4 nodes", marks=pytest.mark.heavy)])   # make test-heavy
def test_nodes_with_the_look_ahead_network_raise_exactly_the_alerts_of_one_service(cuts):
    ref = nodefeed.single(learned=True)
    assert any("lookahead" in r["predictor"] for r in ref)
    assert nodefeed.canon(ref) != nodefeed.canon(nodefeed.single())      # the network changes the alerts
    layout = Layout.parse(*cuts, halo=nodefeed.HALO_LEARNED)
    out, nodes = nodefeed.in_process(layout, learned=True)
    assert nodefeed.canon(out) == nodefeed.canon(ref)
    assert all(n.service.stats["predicted_by_lookahead"] > 0 for n in nodes.values())


def test_a_look_ahead_prediction_is_the_same_bits_whatever_else_is_in_the_batch():
    """What lets nodes that follow different tracks predict each one as one service does (docs/scale.md)."""
    import numpy as np

    from rlstm_utils.core.threads import one_blas_thread

    net, seen = nodefeed.lookahead(), []

    class Spy:                                   # the network, keeping the windows the service gives it
        def __getattr__(self, name):
            return getattr(net, name)

        def predict_at(self, X, T, tau):
            seen.append((X, T, tau))
            return net.predict_at(X, T, tau)

    svc = nodefeed.learned_service()
    svc.learned = Spy()
    for rec in nodefeed.records()[:600]:
        svc.step(rec)
    X, T, tau = (np.concatenate(a) for a in zip(*seen))
    rng = np.random.default_rng(0)
    with one_blas_thread():                      # as the service predicts
        whole = net.predict_at(X, T, tau)
        for n in (1, 2, 3, 5, 8, 17, 64, len(X) // 2):
            rows = rng.choice(len(X), n, replace=False)
            assert np.array_equal(net.predict_at(X[rows], T[rows], tau[rows]), whole[rows]), n
    assert len(X) > 200


def test_a_node_with_the_look_ahead_network_restarts_from_its_snapshot_and_refuses_another_networks():
    import copy

    from rlstm_utils.predictors.lookahead import LookAhead

    layout = Layout.parse("0", "", halo=nodefeed.HALO_LEARNED)
    out, nodes = nodefeed.in_process(layout, restart=("0-0", 120), learned=True)
    assert nodes["0-0"].counts["restored_at_batch"] == 120
    assert nodefeed.canon(out) == nodefeed.canon(nodefeed.single(learned=True))
    snap = nodes["0-0"].snapshot()
    with pytest.raises(ValueError, match=r"other service settings \(config, learned, radius, spread\)"):
        Node("0-0", layout, nodefeed.service()).restore(snap)          # a node started without --learned
    net = copy.deepcopy(nodefeed.lookahead().net)
    net.weights[0] = (net.weights[0][0] + 1e-9, net.weights[0][1])
    other = nodefeed.learned_service()
    other.learned = LookAhead(net, nodefeed.lookahead().prior)        # other weights, the same window
    with pytest.raises(ValueError, match=r"other service settings \(learned\)"):
        Node("0-0", layout, other).restore(snap)


def test_without_the_halo_the_nodes_miss_alerts_on_the_edges():
    out, _ = nodefeed.in_process(Layout.parse("0", "", halo=0))
    assert nodefeed.canon(out) != nodefeed.canon(nodefeed.single())


def test_the_router_counts_what_it_cannot_route_and_drops_reports_from_the_future():
    r = Router(Layout.parse("0", "", 1), nodefeed.ORIGIN, nodefeed.GRID_M)
    lat, lon = nodefeed.ORIGIN
    assert r.take(Velocity("AAAAAA", 100.0, 10.0, 0.0, 0.0)) == []          # before any position
    assert r.take(Position("AAAAAA", 100.0, lat, lon, 100.0)) == []
    assert r.take(Position("AAAAAA", 5000.0, lat, lon, 100.0)) == []         # 80 minutes ahead
    out = r.take(Position("AAAAAA", 101.5, lat, lon + 1e-4, 100.0))
    assert [(b, n) for b, n, _ in out] == [("0-0", 1), ("1-0", 1)]           # batch 1 to both blocks
    assert r.summary()["before_position"] == 1 and r.summary()["future_time"] == 1
    first = wire.decode_batch(out[0][2])
    assert first["end"] == 101.0 and [p.t for p in first["records"]] == [100.0]


def test_a_node_says_when_batches_are_missing_and_skips_a_batch_delivered_twice(caplog):
    layout = Layout.parse("", "", 0)
    node = Node("0-0", layout, nodefeed.service())
    batch = {"end": 2.0, "clock": 1.0, "n": 1, "last": False, "records": []}
    node.take(batch)
    node.take(batch)
    with caplog.at_level(logging.ERROR):
        node.take({**batch, "n": 4, "end": 5.0})
    assert node.counts["batches_repeated"] == 1 and node.counts["batches_missing"] == 2
    assert "batches 2 to 3 never arrived" in caplog.text


def test_a_node_needs_the_shared_origin_and_the_batch_grid():
    from rlstm_utils.surveillance.service import Service, ServiceConfig

    with pytest.raises(ValueError, match="origin"):
        Node("0-0", Layout(), Service(ServiceConfig(tick_grid=True)))
    with pytest.raises(ValueError, match="tick_grid"):
        Node("0-0", Layout(), Service(ServiceConfig(), origin=nodefeed.ORIGIN))


def test_the_nodes_command_needs_the_origin_and_credentials_off_the_loopback(capsys, monkeypatch):
    from rlstm_utils.cli import nodes
    from rlstm_utils.nodes.seal import KEY_ENV

    monkeypatch.setenv(KEY_ENV, nodefeed.SEAL.hex())
    assert nodes.main(["alerts", "--alerts", "-"]) == 2
    assert "nodes need --origin LAT,LON" in capsys.readouterr().err
    assert nodes.main(["alerts", "--alerts", "-", "--origin=36,120", "--broker", "nats://10.1.2.3:4222"]) == 2
    assert "not on the loopback: give --token or --user/--password" in capsys.readouterr().err
    assert nodes.main(["node", "--block", "2-0", "--origin=36,120", "--cut-x", "0"]) == 2
    assert "no block '2-0' in this layout: choose from 0-0, 1-0" in capsys.readouterr().err
    assert nodes.main(["node", "--block", "0-0", "--origin=36,120", "--max-speed", "0"]) == 2
    assert "--max-speed must be a speed > 0" in capsys.readouterr().err
    assert nodes.main(["node", "--block", "0-0", "--origin=36,120", "--learned", "mix"]) == 2
    assert "nodes --learned mix: not offered on nodes" in capsys.readouterr().err


def test_with_the_look_ahead_network_the_halo_covers_its_window():
    import argparse

    from rlstm_utils.cli import nodes

    p = argparse.ArgumentParser()
    nodes.add_parser(p.add_subparsers(dest="cmd"))
    args = ["nodes", "router", "--replay", "feed.sbs", "--origin=36,120"]
    assert nodes._layout(p.parse_args(args)).halo == 2                   # 40 x (30 + 10 + 15 x 3) + 525 = 3.9 km
    learned = p.parse_args([*args, "--learned", "lookahead"])
    assert nodes._layout(learned).halo == 9                           # 128 x 3 s: 17.5 km
    assert nodes._tail(learned, nodes._layout(learned))[-2:] == ["--learned", "lookahead"]   # nodes local passes it


def test_a_track_faster_than_the_halo_was_sized_for_is_counted_and_warned_about(caplog):
    node = Node("0-0", Layout(), nodefeed.service(), v_max=40.0)
    lat, lon = nodefeed.ORIGIN
    with caplog.at_level(logging.WARNING):
        for k in range(4):                       # 100 m north per second: 100 m/s
            rec = Position("ABCDEF", 10.0 + k, lat + k * 100 / 111_000, lon, 100.0)
            node.take({"end": 11.0 + k, "clock": rec.t, "n": k + 1, "last": False, "records": [rec]})
    assert node.counts["too_fast"] == 1 and "ABCDEF flies 100 m/s, faster than the 40 m/s" in caplog.text


def test_the_alerts_consumer_writes_in_the_order_of_the_instants_once_every_node_is_past_them():
    from rlstm_utils.nodes.alerts import Order

    order = Order(["0-0", "1-0"])
    order.hold({"id": "b", "state": "update"}, 12.0)     # from the node that runs ahead (1-0)
    order.reached("1-0", 12.0)
    assert order.ready() == []                            # 0-0 has not got there
    order.hold({"id": "b", "state": "new"}, 11.0)         # the alert's opening, from 0-0, before its handover
    order.hold({"id": "a", "state": "closed"}, 11.0)
    order.reached("0-0", 11.0)
    assert [(r["id"], r["state"]) for r, _ in order.ready()] == [("a", "closed"), ("b", "new")]
    order.reached("0-0", float("inf"))                    # done
    assert [(r["id"], r["state"]) for r, _ in order.ready()] == [("b", "update")]
    with pytest.raises(ValueError, match="not in this layout"):
        order.reached("2-0", 1.0)


def test_a_node_that_says_nothing_holds_the_others_alerts_back_for_a_while_only(caplog):
    from rlstm_utils.nodes.alerts import Order

    order = Order(["0-0", "1-0"], wait_s=10.0)
    order.hold({"id": "a", "state": "new"}, 20.0, wall=100.0)
    order.reached("1-0", 20.0)                            # 0-0 silent (stopped, cut off)
    assert order.ready(wall=105.0) == []
    with caplog.at_level(logging.WARNING):
        assert [r["id"] for r, _ in order.ready(wall=110.0)] == ["a"]
    assert order.early == 1 and "nodes ['0-0'] are behind feed time 20.0 by more than 10 s" in caplog.text


def test_an_update_of_an_alert_that_never_opened_in_the_file_is_written_counted_and_warned_about(caplog, tmp_path):
    from rlstm_utils.nodes.alerts import Writer, read_back
    from rlstm_utils.surveillance.sink import AlertFile

    path = tmp_path / "alerts.jsonl"
    sink = AlertFile(path)
    w = Writer(sink)
    rec = {"t": "2026-12-22T00:00:01.000Z", "id": "A-B-x", "state": "new"}
    assert w.take(rec) and not w.take(rec)                       # the second time: a duplicate, not written
    w.take({**rec, "t": "2026-12-22T00:00:06.000Z", "state": "update"})
    with caplog.at_level(logging.WARNING):
        w.take({**rec, "id": "A-B-y", "state": "update"})        # opened by a node that did not see it open
    sink.close()
    assert w.counts["without_opening"] == 1 and w.counts["duplicates"] == 1 and "never opened here" in caplog.text
    keys, opened = read_back(path)
    assert len(keys) == 3 and opened == {"A-B-x"}                 # opened, updated, still open
