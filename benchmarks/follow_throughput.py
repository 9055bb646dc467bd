"""``follow`` throughput: how many UAVs reporting every 2 s the service keeps up with, measured.

N UAVs fly straight lines at 8-25 m/s in a square airspace (density held at
about one UAV per 0.25 km^2), reporting every 2 s with jitter and GNSS noise.
Their SBS lines go through the whole chain -- parsing, online cleaning,
lockstep prediction, conflict probe of all pairs, alert book -- as fast as
possible. Reported per N: feed seconds handled per wall second (>= 1 keeps up
in real time), reports per second, and the latency per report (arrival to
published prediction and probe) and per batch.

    python benchmarks/follow_throughput.py [--uavs 250,500,1000,2000,4000] [--feed-s 60] [--predictor cv]
"""
from __future__ import annotations

import argparse
import logging
import time

import numpy as np
import pandas as pd

from rlstm_utils import simulate
from rlstm_utils.surveillance import conflicts, predict, sbs
from rlstm_utils.surveillance.service import Service, ServiceConfig

INTERVAL_S = 2.0


def traffic(n: int, feed_s: float, seed: int = 0) -> pd.DataFrame:
    """``n`` straight-flying UAVs reporting every ~2 s for ``feed_s`` seconds, in the tidy schema."""
    rng = np.random.default_rng(seed)
    half = 250.0 * np.sqrt(n)                          # ~ one UAV per 0.25 km^2
    k = int(feed_s / INTERVAL_S)
    t = rng.uniform(0, INTERVAL_S, (n, 1)) + INTERVAL_S * np.arange(k) + rng.uniform(-0.2, 0.2, (n, k))
    heading, speed = rng.uniform(0, 2 * np.pi, n), rng.uniform(8, 25, n)
    x = rng.uniform(-half, half, (n, 1)) + (speed * np.cos(heading))[:, None] * t + rng.normal(0, 2.5, (n, k))
    y = rng.uniform(-half, half, (n, 1)) + (speed * np.sin(heading))[:, None] * t + rng.normal(0, 2.5, (n, k))
    z = rng.uniform(40, 150, (n, 1)) + rng.normal(0, 1.0, (n, k))
    mpd_n, mpd_e = 110_959.0, 90_164.0                 # metres per degree at 36 N
    lat0, lon0, _ = simulate.CENTRE
    ids = np.repeat([f"u{i:05d}" for i in range(n)], k)
    return pd.DataFrame({"traj_id": ids, "flight_id": ids, "t": t.ravel(), "lat": lat0 + y.ravel() / mpd_n,
                             "lon": lon0 + x.ravel() / mpd_e, "alt": z.ravel()})


def measure(n: int, feed_s: float, motion, radius) -> dict:
    lines = list(sbs.to_sbs(traffic(n, feed_s), callsign_every=10 ** 9))
    service = Service(ServiceConfig(status_every_s=0), motion=motion, radius={motion.name: radius})
    t0 = time.perf_counter()
    for line in lines:
        service.step(line)
    service.finish()
    wall = time.perf_counter() - t0
    s = service.summary()
    return {"uavs": n, "reports": s["reports"], "wall_s": round(wall, 2), "realtime_factor": round(feed_s / wall, 2),
                "keeps_up": feed_s / wall >= 1.0, "reports_per_s": round(s["reports"] / wall),
                "latency_p50_ms": s["latency_ms"]["p50"], "latency_p95_ms": s["latency_ms"]["p95"],
                "latency_p99_ms": s["latency_ms"]["p99"], "batch_p50_ms": s["batch_ms"]["p50"],
                "batch_p99_ms": s["batch_ms"]["p99"], "pairs_probed_per_batch": round(s["probed_pairs"] / s["batches"]),
                "alerts": s["alerts"].get("new", 0)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--uavs", default="250,500,1000,2000,4000")
    p.add_argument("--feed-s", type=float, default=60.0, help="feed seconds simulated per size")
    p.add_argument("--predictor", default="cv")
    p.add_argument("--level", type=float, default=0.9, help="conformal level of the error radius")
    args = p.parse_args()
    logging.basicConfig(level=logging.WARNING)
    motion = predict.motion(args.predictor)
    radius = conflicts.calibrate(motion, simulate.simulate(40, seed=1000), level=args.level)
    rows = [measure(int(n), args.feed_s, motion, radius) for n in args.uavs.split(",")]
    print(f"follow throughput, predictor {args.predictor}, radius at {args.level:.0%}, "
          f"reports every {INTERVAL_S:g} s, {args.feed_s:g} feed seconds per row")
    print(pd.DataFrame(rows).to_string(index=False))


if __name__ == "__main__":
    main()
