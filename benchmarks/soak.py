"""Soak: ``follow``'s service over a long feed with faults, against the same feed clean.

N UAVs (default 1,000, chapter 7's density) report every 2 s for ``--feed-min`` minutes of feed time (default
30). The clean run steps the SBS lines straight through the service. The faulted run reads the same lines
through a loopback TCP server that closes the connection every ``--reconnect-min`` minutes (the client
reconnects), inserts a garbled line every 1,000 lines and, every 10 minutes (``--glitch-min``), a burst of
five reports stamped 5 hours ahead (a receiver's clock glitch). No fault replaces a position report.
Reported: resident memory after 5 minutes of feed and at the end, the p99 latency per report, and whether
every alert of the clean run is in the faulted run with the same pair and opening time.

    python benchmarks/soak.py [--uavs 1000] [--feed-min 30] [--reconnect-min 5] [--glitch-min 10]
"""
from __future__ import annotations

import argparse
import logging
import socket
import threading
import time

from rlstm_utils.core.errors import FeedLost
from rlstm_utils.encounters.scenario_study import INTERVAL_S, traffic
from rlstm_utils.feeds import feed, sbs
from rlstm_utils.surveillance import predict
from rlstm_utils.surveillance.calibration import spread_for
from rlstm_utils.surveillance.service import Service, ServiceConfig


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS")) / 1024


def service(spread) -> Service:
    motion = predict.motion("kf")
    return Service(ServiceConfig(status_every_s=0), motion=motion, spread=spread)


def faulted(lines: list[bytes], t0: float, reconnect_s: float, glitch_s: float = 600.0) -> list[list[bytes]]:
    """The lines cut into connections of ``reconnect_s`` feed seconds, with garbage and a clock glitch every
    ``glitch_s`` feed seconds."""
    chunks, current, next_cut, next_glitch = [], [], t0 + reconnect_s, t0 + glitch_s
    for k, line in enumerate(lines):
        t = _time(line)
        if t is not None and t >= next_cut:
            chunks.append(current)
            current, next_cut = [], next_cut + reconnect_s
        if k % 1000 == 999:
            current.append(b"MSG,3,1,1,\xff\xfe,garbled")
        if t is not None and t >= next_glitch:
            next_glitch += glitch_s
            current += [_restamp(line, 5 * 3600.0) for _ in range(5)]
        current.append(line)
    return [*chunks, current]


_PARSER = sbs.Parser()


def _time(line: bytes) -> float | None:
    rec = _PARSER.line(line)
    return rec.t if isinstance(rec, sbs.Position) else None


def _restamp(line: bytes, ahead_s: float) -> bytes:
    """The same report stamped ``ahead_s`` seconds later (generated and logged times alike)."""
    f = line.decode().split(",")
    f[6], f[7] = f[8], f[9] = sbs._stamp(_time(line) + ahead_s)
    return ",".join(f).encode()


class Server:
    """Serves each chunk on one connection, then closes it; the client reconnects for the next."""

    def __init__(self, chunks):
        self.chunks = chunks
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.sock.settimeout(60)
        self.port = self.sock.getsockname()[1]
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        with self.sock:
            for chunk in self.chunks:
                conn, _ = self.sock.accept()
                with conn:
                    conn.sendall(b"".join(line + b"\r\n" for line in chunk))


def run(svc: Service, messages, t0: float) -> dict:
    """Step every message; memory after 5 feed minutes and at the end."""
    mem5 = None
    wall = time.perf_counter()
    try:
        for m in messages:
            svc.step(m)
            if mem5 is None and svc.now >= t0 + 300.0:
                mem5 = rss_mb()
    except FeedLost:              # the server served its last chunk and stopped: the end of this feed
        pass
    svc.finish()
    s = svc.summary()
    return {"wall_s": round(time.perf_counter() - wall, 1), "rss_5min_mb": round(mem5 or 0.0, 1),
            "rss_end_mb": round(rss_mb(), 1), "p99_ms": s["latency_ms"]["p99"], "reports": s["reports"],
            "skipped": s["skipped"], "alerts": s["alerts"], "connected": svc.stats["connected"],
            "reconnects": svc.stats["reconnects"],
            "opened": {(r["a"], r["b"], r["t"]) for r in svc.alerts.written if r["state"] == "new"}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--uavs", type=int, default=1000)
    ap.add_argument("--feed-min", type=float, default=30.0)
    ap.add_argument("--reconnect-min", type=float, default=5.0)
    ap.add_argument("--glitch-min", type=float, default=10.0)
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    spread = {"kf": spread_for(predict.motion("kf"))}
    lines = [line.encode() for line in sbs.to_sbs(traffic(args.uavs, 60.0 * args.feed_min), callsign_every=10 ** 9)]
    t0 = sbs.DEFAULT_BASE.timestamp()
    print(f"{args.uavs} UAVs every {INTERVAL_S:g} s for {args.feed_min:g} feed minutes: {len(lines):,} lines")
    clean = run(service(spread), lines, t0)
    chunks = faulted(lines, t0, 60.0 * args.reconnect_min, 60.0 * args.glitch_min)
    server = Server(chunks)
    svc = service(spread)
    messages = feed.tcp_lines("127.0.0.1", server.port, reconnect=3, backoff=0.05, events=svc.stats,
                              idle_timeout=30.0)
    hurt = run(svc, messages, t0)
    for name, r in (("clean", clean), ("faulted", hurt)):
        shown = {k: v for k, v in r.items() if k != "opened"}
        print(f"{name}: {shown}")
    missing = clean["opened"] - hurt["opened"]
    grow = hurt["rss_end_mb"] / max(hurt["rss_5min_mb"], 1e-9) - 1
    print(f"memory: {hurt['rss_5min_mb']} MB after 5 feed minutes, {hurt['rss_end_mb']} MB at the end "
          f"({100 * grow:+.1f} %; target within 10 %)")
    print(f"p99 latency per report {hurt['p99_ms']} ms (target below the {1000 * INTERVAL_S:g} ms report interval)")
    print(f"alerts of the clean run missing from the faulted run: {len(missing)} of {len(clean['opened'])}")


if __name__ == "__main__":
    main()
