"""One deployment, one set of settings: a member started with other layout or service settings than the
messages it reads refuses to go on, in one line naming each setting that differs, instead of writing alerts
that differ from one service's without a word."""
import asyncio
import dataclasses

import nodefeed
import pytest
from nodefeed import SEAL

from rlstm_utils.core.errors import ConfigError
from rlstm_utils.nodes import alerts, fingerprint, node, router
from rlstm_utils.nodes.layout import Layout
from rlstm_utils.surveillance.service import Service
from rlstm_utils.surveillance.sink import AlertFile


def _node(block, layout, **alert_settings):
    s = nodefeed.service("radius")
    if alert_settings:
        config = dataclasses.replace(s.config, alerts=dataclasses.replace(s.config.alerts, **alert_settings))
        s = Service(config, motion=s.motion, spread=s.spread, radius=s.radius, origin=nodefeed.ORIGIN)
    return node.Node(block, layout, s, nodefeed.V_MAX)


def test_a_node_refuses_batches_cut_with_another_halo(url):
    async def deployment():
        task = asyncio.create_task(node.run(_node("0-0", Layout.parse("0", "", nodefeed.HALO)), url, SEAL))
        await router.route(nodefeed.records(), router.Router(Layout.parse("0", "", 0), nodefeed.ORIGIN,
                                                             nodefeed.GRID_M), url, SEAL)
        return await task

    with pytest.raises(ConfigError, match=r"the router was started with other layout settings: halo 0 \(here 3\)"):
        asyncio.run(asyncio.wait_for(deployment(), 60))


async def _deployment(url, tmp_path, layout, nodes, consumer_layout):
    """``nodes`` (Node objects) and one consumer cut as ``consumer_layout`` on the feed routed as ``layout``."""
    sink = AlertFile(tmp_path / "alerts.jsonl")
    tasks = [asyncio.create_task(node.run(n, url, SEAL)) for n in nodes]
    mine = fingerprint.layout_settings(consumer_layout, nodefeed.ORIGIN, nodefeed.GRID_M, 1.0)
    consumer = asyncio.create_task(alerts.run(alerts.Writer(sink), url, layout.blocks(), SEAL, layout=mine))
    await router.route(nodefeed.records(), router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M), url, SEAL)
    await asyncio.gather(*tasks)
    try:
        return await consumer
    finally:
        sink.close()


def test_the_consumer_refuses_a_node_with_other_minima(url, tmp_path):
    layout = Layout.parse("0", "", nodefeed.HALO)
    nodes = [_node("0-0", layout), _node("1-0", layout, min_h_m=100.0)]
    with pytest.raises(ConfigError, match=r"config\.alerts\.min_h_m (100\.0 \(here 50\.0\)|50\.0 \(here 100\.0\))"):
        asyncio.run(asyncio.wait_for(_deployment(url, tmp_path, layout, nodes, layout), 90))


def test_the_consumer_refuses_nodes_cut_otherwise(url, tmp_path):
    layout = Layout.parse("0", "", nodefeed.HALO)
    nodes = [_node(b, layout) for b in layout.blocks()]
    with pytest.raises(ConfigError, match=r"cut_y \[\] \(here \[0\]\)"):
        asyncio.run(asyncio.wait_for(_deployment(url, tmp_path, layout, nodes, Layout.parse("0", "0", nodefeed.HALO)),
                                     90))
