"""A small recorded feed for the multi-node tests, and one service's alerts on it.

The encounter scenario (seed 3: 6 planned encounters, 2 distractors, ~1,000 reports; a velocity message
after every 7th report) on a plane of 1 km cells whose origin puts the block edges of cuts at column 0 and
row 0 through the middle encounter site (its corner), so encounters happen on edges and tracks cross them.
``learned=True``: the services also run the look-ahead network (``follow --learned lookahead``, its shipped
weights) on tracks with 15 reports or more."""
import json
from functools import lru_cache

from rlstm_utils.data.simulate import CENTRE
from rlstm_utils.encounters import scenario
from rlstm_utils.feeds import sbs
from rlstm_utils.nodes import wire
from rlstm_utils.nodes.layout import Layout
from rlstm_utils.nodes.node import Node
from rlstm_utils.nodes.router import Router
from rlstm_utils.nodes.seal import Seal
from rlstm_utils.surveillance import predict
from rlstm_utils.surveillance.conflicts import Radius
from rlstm_utils.surveillance.service import Service, ServiceConfig
from rlstm_utils.surveillance.tracks import Grid, TrackConfig
from rlstm_utils.surveillance.uncertainty import Spread

GRID_M = 1000.0
SEAL = Seal(bytes(range(32)))        # the test deployment's key
ORIGIN = tuple(float(v) for v in Grid(GRID_M, CENTRE[:2]).latlon(500.0, 500.0))
HALO = 3      # cells: the formula at the scenario's fastest 25 m/s, 25 x (30 + 10 + 45) + 500 + 25 = 2.65 km
HALO_LEARNED = 12   # with the look-ahead network's window of 128 reports: 25 x (30 + 10 + 384) + 525 = 11.1 km
V_MAX = 40.0  # the nodes warn above this: GNSS noise makes a 25 m/s UAV's own speed read up to ~33 m/s
SPREAD = {"kf": Spread(lags=(2.0, 10.0, 40.0), horizontal=(1.5, 2.0, 3.0), vertical=(1.5, 2.0, 3.0), level=0.9)}


@lru_cache(maxsize=1)
def _scenario():
    df, _ = scenario.encounters(seed=3, n_pairs=6, n_distractors=2)
    return df


def lines() -> list[str]:
    return list(sbs.to_sbs(_scenario()))


@lru_cache(maxsize=1)
def _records() -> tuple:
    out = []
    for k, rec in enumerate(sbs.parse(lines())):
        out.append(rec)
        if isinstance(rec, sbs.Position) and k % 7 == 0:
            out.append(sbs.Velocity(rec.hex, rec.t, 14.0, 90.0, float("nan")))
    return tuple(out)


def records() -> list:
    return list(_records())


def service(probe: str = "probability", **config) -> Service:
    """A service as ``follow --tick-grid --grid-m 1000 --origin ORIGIN`` with ``--probe probability`` (a fixed
    spread instead of a calibrated one) or ``--probe radius --level 0``; ``config``: other ServiceConfig fields
    (``live=True``: as on a receiver's feed)."""
    config = ServiceConfig(tracks=TrackConfig(grid_m=GRID_M), tick_grid=True, status_every_s=0, probe=probe,
                           **config)
    return Service(config, motion=predict.motion("kf"), spread=SPREAD, radius={"kf": Radius.zero()}, origin=ORIGIN)


@lru_cache(maxsize=1)
def lookahead():
    from rlstm_utils.encounters.lookahead_training import load_default

    return load_default()


def learned_service(probe: str = "probability") -> Service:
    """:func:`service` with ``--learned lookahead`` (the shipped weights; kf's fixed spread or zero radius for it)."""
    s = service(probe)
    return Service(s.config, motion=s.motion, learned=lookahead(), spread={**s.spread, "lookahead": SPREAD["kf"]},
                   radius={**s.radius, "lookahead": Radius.zero()}, origin=ORIGIN)


@lru_cache(maxsize=4)
def _single(probe: str, learned: bool) -> tuple:
    s = (learned_service if learned else service)(probe)
    for rec in _records():
        s.step(rec)
    s.finish()
    return tuple(s.alerts.written)


def single(probe: str = "probability", learned: bool = False) -> list[dict]:
    """One service's alert records on the whole feed."""
    return [dict(r) for r in _single(probe, learned)]


def in_process(layout: Layout, probe: str = "probability", restart: tuple | None = None,
               learned: bool = False) -> tuple[list[dict], dict]:
    """The router and one node per block without a broker (the messages as bytes, in order): the records
    published, and the nodes. ``restart`` (block, n): that node is replaced after batch n by a new one made
    from its snapshot."""
    router, make = Router(layout, ORIGIN, GRID_M), learned_service if learned else service
    nodes = {b: Node(b, layout, make(probe), v_max=V_MAX) for b in layout.blocks()}
    out = []
    for rec in [*_records(), None]:
        for block, n, payload in router.take(rec) if rec is not None else router.end():
            out += nodes[block].take(wire.decode_batch(payload))
            if restart == (block, n):
                snap = nodes[block].snapshot()
                nodes[block] = Node(block, layout, make(probe), v_max=V_MAX)
                nodes[block].restore(snap)
    return out, nodes


def canon(records) -> list[str]:
    """Alert records as sorted JSON text: equal lists mean the same records, as many times each."""
    return sorted(json.dumps(r, sort_keys=True) for r in records)
