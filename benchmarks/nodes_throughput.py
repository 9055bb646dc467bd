"""The multi-node deployment's cost: one service against the router, the broker and 1, 2 or 4 nodes.

The load is chapter 7's (:func:`rlstm_utils.encounters.scenario_study.traffic`: N UAVs flying straight at 8-25 m/s,
one per 0.25 km^2, reporting every 2 s), parsed once. Measured, each part alone on this machine:

* **one service** (``follow --tick-grid``): every report through :meth:`Service.step`;
* **the router**: :meth:`Router.take` over every report, batch messages encoded (no broker);
* **the broker**: those messages published to a local ``nats-server`` (acknowledged, file store) while
  one pull consumer per block fetches and decodes them, in one event loop: wall time per report and the
  transit of a batch from its publication to its receipt (p50, p99);
* **each node** of a layout of 1, 2 or 4 blocks, alone: the batches of its block through :class:`Node`
  (decode, the service, ownership): reports it takes (its block and halo), wall time, latency per report;
* **the deployment** as ``nodes local`` runs it (every process at once, on the machine's cores), wall time
  from the first batch to the last alert, when ``--processes`` is given.

Also checked: the alerts of every layout equal the single service's.

    python benchmarks/nodes_throughput.py [--uavs 1000] [--feed-s 60] [--nodes 1,2,4] [--processes]
                                          [--learned lookahead]
"""
from __future__ import annotations

import argparse
import asyncio
import json
import logging
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rlstm_utils.data import simulate
from rlstm_utils.encounters.scenario_study import traffic
from rlstm_utils.feeds import sbs
from rlstm_utils.nodes import broker, wire
from rlstm_utils.nodes.layout import Layout, halo_cells, halo_m
from rlstm_utils.nodes.node import Node
from rlstm_utils.nodes.router import Publisher, Router
from rlstm_utils.nodes.seal import Seal
from rlstm_utils.surveillance import calibration, predict
from rlstm_utils.surveillance.service import Service, ServiceConfig
from rlstm_utils.surveillance.tracks import TrackConfig

CUTS = {1: ("", ""), 2: ("0", ""), 4: ("0", "0")}
ORIGIN = tuple(float(v) for v in simulate.CENTRE[:2])


def _ms(values) -> tuple:
    p = np.percentile(np.asarray(values) * 1e3, [50, 99])
    return round(float(p[0]), 2), round(float(p[1]), 2)


def _service(args, spread, learned=None) -> Service:
    config = ServiceConfig(tracks=TrackConfig(grid_m=args.grid_m), tick_grid=True, status_every_s=0,
                           probe="probability")
    return Service(config, motion=predict.motion(args.predictor), learned=learned, spread=spread, origin=ORIGIN)


def _canon(records) -> list:
    return sorted(json.dumps(r, sort_keys=True) for r in records)


async def _through_broker(url: str, messages: list, blocks: list, pace: float | None = None) -> dict:
    """Publish ``messages`` and consume them per block at once; wall time and per-batch transit. ``pace``:
    publish each batch at its boundary's feed time, ``pace`` times real time (None: as fast as possible)."""
    nc = await broker.connect(url, "bench")
    js = nc.jetstream()
    await broker.ensure_streams(js)
    sent: dict = {}
    transit: list = []
    total = sum(1 for _ in messages)

    async def consume(block):
        sub = await js.pull_subscribe(broker.report_subject(block), durable=f"bench-{block}",
                                      stream=broker.REPORTS)
        got = 0
        while got < total // len(blocks):
            for msg in await sub.fetch(64, timeout=10):
                batch = wire.decode_batch(msg.data)
                transit.append(time.perf_counter() - sent[(block, batch["n"])])
                await msg.ack()
                got += 1

    ends = [wire.decode_batch(messages[k][2])["end"] for k in range(0, len(messages), len(blocks))]
    t0 = time.perf_counter()
    readers = [asyncio.create_task(consume(b)) for b in blocks]
    pub = Publisher(js, Seal.new())
    for k in range(0, len(messages), len(blocks)):
        chunk = messages[k:k + len(blocks)]
        if pace and ends[k // len(blocks)] is not None:
            wait = (ends[k // len(blocks)] - ends[0]) / pace - (time.perf_counter() - t0)
            if wait > 0:
                await asyncio.sleep(wait)
        now = time.perf_counter()
        for b, n, _ in chunk:
            sent[(b, n)] = now
        await pub.send(chunk)
    await pub.drain()
    published = time.perf_counter() - t0
    await asyncio.gather(*readers)
    wall = time.perf_counter() - t0
    await nc.close()
    return {"publish_s": published, "wall_s": wall, "transit_ms": _ms(transit)}


def _cpu_s(pid: int) -> float:
    """CPU seconds (user + system) a process has used so far (Linux /proc)."""
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _server_cpu(messages, blocks) -> tuple[dict, float]:
    """The flood run against a nats-server of our own: its result and the server's CPU seconds."""
    port = broker.free_port()
    with tempfile.TemporaryDirectory() as store:
        proc = subprocess.Popen([broker.server_path(), "-js", "-sd", store, "-a", "127.0.0.1", "-p", str(port)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            time.sleep(0.5)
            before = _cpu_s(proc.pid)
            out = asyncio.run(_through_broker(f"nats://127.0.0.1:{port}", messages, blocks))
            return out, _cpu_s(proc.pid) - before
        finally:
            proc.terminate()
            proc.wait()


def _processes(args, n_nodes: int, sbs_path: Path, layout: Layout) -> float:
    """``nodes local --nodes N`` on the SBS file: wall seconds of the whole run (processes' start included)."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "rlstm_utils.cli.nodes", "local", "--replay", str(sbs_path),
               "--alerts", f"{tmp}/alerts.jsonl", "--nodes", str(n_nodes), f"--origin={ORIGIN[0]},{ORIGIN[1]}",
               "--grid-m", str(args.grid_m), "--halo", str(layout.halo), "--predictor", args.predictor,
               "--status-every", "0", *(["--learned", args.learned] if args.learned else [])]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        return time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--uavs", type=int, default=1000)
    p.add_argument("--feed-s", type=float, default=60.0)
    p.add_argument("--nodes", default="1,2,4")
    p.add_argument("--grid-m", type=float, default=2000.0)
    p.add_argument("--predictor", default="kf")
    p.add_argument("--max-speed", type=float, default=40.0)
    p.add_argument("--pace", type=float, default=10.0, help="times real time of the paced broker run")
    p.add_argument("--processes", action="store_true", help="also run nodes local per layout (every process at once)")
    p.add_argument("--learned", default=None, choices=("lookahead",),
                   help="also the look-ahead network (as nodes --learned lookahead)")
    args = p.parse_args()
    logging.basicConfig(level=logging.WARNING)
    spread = {args.predictor: calibration.spread_for(predict.motion(args.predictor))}
    learned = None
    if args.learned:
        from rlstm_utils.cli.follow import learned_predictor

        learned = learned_predictor(args.learned)
        spread[learned.name] = calibration.spread_for(learned)
    lines = list(sbs.to_sbs(traffic(args.uavs, args.feed_s), callsign_every=10 ** 9))
    records = list(sbs.parse(lines))
    n_rep = sum(isinstance(r, sbs.Position) for r in records)
    print(f"nodes throughput: {args.uavs} UAVs reporting every 2 s, {args.feed_s:g} feed s, {n_rep} reports, "
          f"{args.predictor}{' + ' + args.learned if args.learned else ''} + probability probe, {args.grid_m:g} m "
          f"cells; {platform.node()}, "
          f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")

    s = _service(args, spread, learned)
    t0 = time.perf_counter()
    for r in records:
        s.step(r)
    s.finish()
    one = time.perf_counter() - t0
    ref = _canon(s.alerts.written)
    per_report = one / n_rep
    lat = s.summary()["latency_ms"]
    print(f"one service: {one:.2f} s, {n_rep / one:.0f} reports/s, {1e6 * per_report:.0f} us/report, latency p50 "
          f"{lat['p50']} ms p99 {lat['p99']} ms, {len(ref)} alert records")

    window = max(predict.WINDOW, int(getattr(learned, "window", 0)))        # as nodes size it
    halo = halo_cells(halo_m(30.0, 10.0, window, 3.0, args.max_speed, 500.0), args.grid_m)
    sbs_path = None
    if args.processes:
        sbs_path = Path(tempfile.mkdtemp()) / "traffic.sbs"
        sbs_path.write_text("\n".join(lines) + "\n")
    for n_nodes in (int(v) for v in args.nodes.split(",")):
        layout = Layout.parse(*CUTS[n_nodes], halo)
        router = Router(layout, ORIGIN, args.grid_m)
        t0 = time.perf_counter()
        messages = [m for r in records for m in router.take(r)] + router.end()
        routed = time.perf_counter() - t0
        bk, server_s = _server_cpu(messages, layout.blocks())
        with broker.local_server() as url:       # a fresh broker: the same ids again would be de-duplicated
            paced = asyncio.run(_through_broker(url, messages, layout.blocks(), args.pace))
        out, rows = [], []
        for b in layout.blocks():
            node = Node(b, layout, _service(args, spread, learned), args.max_speed)
            mine = [m[2] for m in messages if m[0] == b]
            t0 = time.perf_counter()
            for payload in mine:
                out += node.take(wire.decode_batch(payload))
            wall = time.perf_counter() - t0
            sm = node.service.summary()
            rows.append((b, sm["reports"], wall, sm["latency_ms"]))
        same = _canon(out) == ref
        copies = router.counts["copies"] / router.counts["routed"]
        print(f"\n{n_nodes} node(s), halo {halo} cells: router {1e6 * routed / n_rep:.1f} us/report "
              f"({copies:.2f} copies per report); broker publish + consume {1e6 * bk['wall_s'] / n_rep:.1f} "
              f"us/report (publish alone {1e6 * bk['publish_s'] / n_rep:.1f}), batch transit p50/p99 "
              f"{bk['transit_ms'][0]}/{bk['transit_ms'][1]} ms (paced at {args.pace:g}x real time: "
              f"{paced['transit_ms'][0]}/{paced['transit_ms'][1]} ms); alerts equal one service's: {same}")
        overhead = (routed + bk["wall_s"]) / one
        print(f"  router + broker per report: {100 * overhead:.1f} % of one service's per-report cost; the "
              f"nats-server process itself {1e6 * server_s / n_rep:.1f} us CPU per report "
              f"({100 * server_s / one:.1f} %)")
        for b, reps, wall, lat in rows:
            print(f"  node {b}: {reps} reports ({100 * reps / n_rep:.0f} % of the feed), {wall:.2f} s alone, "
                  f"{reps / wall:.0f} reports/s, {args.feed_s / wall:.1f}x real time, latency p50 {lat['p50']} "
                  f"p99 {lat['p99']} ms")
        if args.processes:
            print(f"  nodes local (all processes at once, {os.cpu_count()} cores): "
                  f"{_processes(args, n_nodes, sbs_path, layout):.1f} s wall")


if __name__ == "__main__":
    main()
