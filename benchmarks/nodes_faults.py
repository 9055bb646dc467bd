"""How long a deployment takes to catch up with a live feed after a fault: a node SIGKILLed and restarted,
and the broker SIGKILLed and restarted on its store.

The feed is the fault tests' (``tests/nodefeed.py``: the encounter scenario, 14 UAVs reporting every 2-3 s,
jittered, 2.5 s the median; 310 s of feed), two nodes (``--cut-x 0``, ``--probe radius --level 0``; the node of
block 0-0 a ``nodes node`` process, the other in this process). The router takes the first half of the
feed as fast as it can, then the rest paced at ``--speed`` times real time (1: real time), one batch per
feed second, each stored before the next. ``--lead`` wall seconds into the paced part:

* **node**: the process of block 0-0 is SIGKILLed; once the router has stored a batch it did not take, it
  is started again (snapshot, replay, then its durable consumer);
* **broker**: nats-server is SIGKILLed with every client connected, and started again at once on the same
  store and port; the router (from the report that opened its last batch, on the same pace), both nodes
  are started again.

Recovery: from that restart until the node of block 0-0 has acknowledged every batch the broker holds
(its durable consumer with nothing pending, past the last batch stored at the restart), in wall seconds
and in the feed's report intervals (``wall_s x speed / 2.5 s``); also the wall time a ``nodes node``
process takes to print its ``--help`` (its imports). The timing is not asserted anywhere.

    python benchmarks/nodes_faults.py [--speed 1] [--lead 5] [--repeat 3] [--json out.json]
"""
from __future__ import annotations

import argparse
import asyncio
import json
import logging
import os
import platform
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import nodefeed  # noqa: E402

from rlstm_utils.nodes import broker, node, router  # noqa: E402
from rlstm_utils.nodes.layout import Layout  # noqa: E402

REPORT_S = 2.5            # the feed's median report interval (2-3 s, jittered)


class Server:
    def __init__(self, store: Path):
        self.store, self.port, self.proc = store, broker.free_port(), None
        self.url = f"nats://127.0.0.1:{self.port}"

    def start(self) -> None:
        self.proc = subprocess.Popen([broker.server_path(), "-js", "-sd", str(self.store), "-a", "127.0.0.1", "-p",
                                      str(self.port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 10
        while True:
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=0.2).close()
                return
            except OSError:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError("nats-server did not start") from None
                time.sleep(0.02)

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(10)


def node_process(url: str, log: Path):
    origin = ",".join(repr(v) for v in nodefeed.ORIGIN)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "RLSTM_DEPLOYMENT_KEY": nodefeed.SEAL.hex()}
    return asyncio.create_subprocess_exec(
        sys.executable, "-m", "rlstm_utils.cli.nodes", "node", "--block", "0-0", "--broker", url, "--cut-x", "0",
        "--halo", str(nodefeed.HALO), "--grid-m", str(nodefeed.GRID_M), f"--origin={origin}", "--probe", "radius",
        "--level", "0", "--status-every", "0", stderr=open(log, "ab"), env=env)


class Paced:
    """The router over ``records[start:]``, the first ``fast`` of them at once, the rest at ``speed`` x real
    time from ``t0`` (wall) for the record at ``anchor``; each batch stored before the next."""

    def __init__(self, layout, records, speed):
        self.layout, self.records, self.speed = layout, records, speed
        self.opened = 0            # the index of the report that opened the router's open batch

    async def run(self, url, start, fast, anchor_t, t0, r):
        nc = await broker.connect(url, "router")
        try:
            js = nc.jetstream()
            await broker.ensure_streams(js)
            if start:
                await router.resume(js, r, nodefeed.SEAL)
            pub = router.Publisher(js, nodefeed.SEAL)
            for k in range(start, len(self.records)):
                rec = self.records[k]
                if k >= fast:
                    await asyncio.sleep(max(0.0, t0 + (rec.t - anchor_t) / self.speed - time.monotonic()))
                out = r.take(rec)
                if out:
                    self.opened = k
                    await pub.send(out)
                    if k >= fast:
                        await pub.drain()
            await pub.send(r.end())
            await pub.drain()
        finally:
            await nc.close()


async def caught_up(url: str, after: int, timeout: float = 120) -> float:
    """Wait until node-0-0 has acknowledged every batch, past stream sequence ``after``; the monotonic time."""
    nc = await broker.connect(url, "watch")
    js = nc.jetstream()
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            try:
                info = await js.consumer_info(broker.REPORTS, "node-0-0")
                if info.delivered.stream_seq > after and info.num_pending == 0 and info.num_ack_pending == 0:
                    return time.monotonic()
            except Exception:            # being made again, or the broker not up yet
                pass
            await asyncio.sleep(0.01)
        raise TimeoutError("node 0-0 did not catch up")
    finally:
        await nc.close()


async def last_seq(url: str) -> int:
    nc = await broker.connect(url, "watch")
    try:
        return (await nc.jetstream().stream_info(broker.REPORTS)).state.last_seq
    finally:
        await nc.close()


async def pending(url: str) -> int:
    nc = await broker.connect(url, "watch")
    try:
        return (await nc.jetstream().consumer_info(broker.REPORTS, "node-0-0")).num_pending
    finally:
        await nc.close()


async def one(fault: str, speed: float, lead: float, tmp: Path) -> dict:
    layout = Layout.parse("0", "", nodefeed.HALO)
    records = nodefeed.records()
    probe = router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M)
    half = next(k for k, rec in enumerate(records) if probe.take(rec) and k > len(records) // 2)
    server = Server(tmp / "store")
    server.start()
    url, log = server.url, tmp / "node.log"
    procs, tasks = [], []
    try:
        def start_nodes():
            other = node.Node("1-0", layout, nodefeed.service("radius"), nodefeed.V_MAX)
            tasks.append(asyncio.create_task(node.run(other, url, nodefeed.SEAL)))

        paced, r = Paced(layout, records, speed), router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M)
        procs.append(await node_process(url, log))
        start_nodes()
        t0 = time.monotonic() + 1.0                     # the paced part starts a second from now
        route = asyncio.create_task(paced.run(url, 0, half, records[half].t, t0, r))
        await asyncio.sleep(max(0.0, t0 + lead - time.monotonic()))
        if fault == "node":
            procs[-1].send_signal(signal.SIGKILL)
            await procs[-1].wait()
            while await pending(url) == 0:              # a batch it did not take
                await asyncio.sleep(0.01)
            after = await last_seq(url)
            t_restart = time.monotonic()
            procs.append(await node_process(url, log))
        else:
            server.kill()
            procs[-1].send_signal(signal.SIGKILL)        # its processes restarted with it, as an operator would
            await procs[-1].wait()
            for t in (route, *tasks):
                t.cancel()
            await asyncio.gather(route, *tasks, return_exceptions=True)
            tasks.clear()
            t_restart = time.monotonic()
            server.start()
            after = await last_seq(url)
            procs.append(await node_process(url, log))
            start_nodes()
            again = router.Router(layout, nodefeed.ORIGIN, nodefeed.GRID_M)
            route = asyncio.create_task(paced.run(url, paced.opened, half, records[half].t, t0, again))
        t_done = await caught_up(url, after)
        wall = t_done - t_restart
        behind = (time.monotonic() - t0) * speed        # feed seconds into the paced part
        route.cancel()
        await asyncio.gather(route, return_exceptions=True)
        return {"fault": fault, "recovery_wall_s": round(wall, 3),
                "recovery_report_intervals": round(wall * speed / REPORT_S, 2),
                "feed_s_into_paced_part": round(behind, 1)}
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        for p in procs:
            if p.returncode is None:
                p.send_signal(signal.SIGKILL)
                await p.wait()
        server.stop()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--speed", type=float, default=1.0, help="the paced part at this many times real time")
    p.add_argument("--lead", type=float, default=5.0, help="wall seconds into the paced part at the fault")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    if broker.server_path() is None:
        print("nats-server is not installed", file=sys.stderr)
        return 2
    logging.getLogger("nats").setLevel(logging.CRITICAL)     # the clients' reconnection attempts while it is down
    for _ in range(2):                           # the second: its files in the page cache, as a restart finds them
        t = time.monotonic()
        subprocess.run([sys.executable, "-m", "rlstm_utils.cli.nodes", "node", "--help"], check=True,
                       stdout=subprocess.DEVNULL, env={**os.environ, "PYTHONPATH": str(ROOT)})
        start_s = round(time.monotonic() - t, 3)
    print(json.dumps({"node_process_start_s": start_s}), flush=True)    # to its --help: the imports
    runs = []
    for fault in ("node", "broker"):
        for _ in range(args.repeat):
            with tempfile.TemporaryDirectory(prefix="rlstm-faults-") as tmp:
                got = asyncio.run(one(fault, args.speed, args.lead, Path(tmp)))
            print(json.dumps(got), flush=True)
            runs.append(got)
    out = {"command": " ".join([Path(sys.argv[0]).name, *(argv if argv is not None else sys.argv[1:])]),
           "speed": args.speed, "lead_s": args.lead, "report_interval_s": REPORT_S, "machine": platform.processor()
           or platform.machine(), "cpus": os.cpu_count(), "load_average": os.getloadavg(),
           "node_process_start_s": start_s, "runs": runs}
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
