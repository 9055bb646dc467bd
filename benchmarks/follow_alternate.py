"""``follow`` at national scale: this checkout against an earlier commit, alternately, on the same feeds.

N UAVs at ``follow_throughput.py``'s density (one per 0.25 km^2) report every 2 s for ``--feed-s`` seconds, either
flying straight lines (``straight``: :func:`rlstm_utils.encounters.scenario_study.traffic`) or the flight patterns
of the encounter model (``patterns``: transit, survey, orbit, inspection, delivery, hover, flown by
:func:`rlstm_utils.data.patterns.fly`; turning and hovering traffic, which flatters the pair pruning less). Each
feed is written once as SBS lines; every run replays it through :meth:`Service.step` in a process of its own
(``PYTHONPATH`` set to this checkout or to ``--baseline``, a worktree of the earlier commit), the two codes
alternating, ``--repeats`` times each. Reported per run: the realtime factor (feed seconds per wall second), the
latency per report and per batch, the pairs probed per batch, the peak resident memory, and a digest of the alert
records (each batch's records as a set: the same digest means the same alerts).

    python benchmarks/follow_alternate.py [--baseline /tmp/base] [--uavs 2000,10000] [--feed-s 60]
        [--pattern straight,patterns] [--per-km2 4] [--repeats 2] [--out reports/results/speed/follow_alternate.json]
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from rlstm_utils.core.provenance import code_version
from rlstm_utils.data import patterns, simulate
from rlstm_utils.encounters.scenario_study import INTERVAL_S, traffic
from rlstm_utils.feeds import sbs

ROOT = Path(__file__).resolve().parents[1]

# the run in a process of its own: only interfaces both commits have
CHILD = r"""
import hashlib, json, resource, sys, time
from rlstm_utils.cli import follow
from rlstm_utils.surveillance import calibration, predict
from rlstm_utils.surveillance.service import Service, ServiceConfig
feed, feed_s = sys.argv[1], float(sys.argv[2])
motion, learned = predict.motion("kf"), follow.learned_predictor("lookahead")
spread = {q.name: calibration.spread_for(q) for q in (motion, learned)}
lines = open(feed).read().splitlines()
svc = Service(ServiceConfig(status_every_s=0, probe="probability"), motion=motion, learned=learned, radius={},
              spread=spread)
svc.alerts.written = __import__("collections").deque(maxlen=None)
t0 = time.perf_counter()
for line in lines:
    svc.step(line)
svc.finish()
wall = time.perf_counter() - t0
s = svc.summary()
records = sorted(json.dumps(r, sort_keys=True) for r in svc.alerts.written)
print(json.dumps({"wall_s": round(wall, 2), "realtime_factor": round(feed_s / wall, 2),
                  "latency_p50_ms": s["latency_ms"]["p50"], "latency_p99_ms": s["latency_ms"]["p99"],
                  "batch_p99_ms": s["batch_ms"]["p99"],
                  "pairs_probed_per_batch": round(s["probed_pairs"] / max(s["batches"], 1)),
                  "alerts": s["alerts"].get("new", 0), "records": len(records),
                  "alerts_digest": hashlib.sha256("\n".join(records).encode()).hexdigest()[:16],
                  "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)}))
"""


def pattern_traffic(n: int, feed_s: float, seed: int = 0, per_km2: float = 4.0) -> pd.DataFrame:
    """``n`` UAVs flying the encounter model's patterns (a random one each, heading and start), ``per_km2`` per
    km^2 as :func:`traffic`, reporting every ~2 s with 2.5 m GNSS noise, in the tidy schema."""
    rng = np.random.default_rng(seed)
    half = 250.0 * np.sqrt(n) * np.sqrt(4.0 / per_km2)
    vehicles = rng.choice(["multirotor", "fixed-wing"], n)
    refs = []
    for v in vehicles:
        pat = rng.choice(sorted(patterns.FOR_VEHICLE[v]))
        ref = patterns.reference(rng, pat, v, patterns.speed_for(rng, v, pat), feed_s + 4.0)
        h = rng.uniform(0, 2 * np.pi)
        x, y = ref[:, 0] * np.cos(h) - ref[:, 1] * np.sin(h), ref[:, 0] * np.sin(h) + ref[:, 1] * np.cos(h)
        refs.append(np.stack([x + rng.uniform(-half, half), y + rng.uniform(-half, half), ref[:, 2] + 40.0], 1))
    truth = patterns.fly(rng, np.stack(refs), np.array([patterns.ACCEL[v] for v in vehicles]))
    k = int(feed_s / INTERVAL_S)
    t = rng.uniform(0, INTERVAL_S, (n, 1)) + INTERVAL_S * np.arange(k) + rng.uniform(-0.2, 0.2, (n, k))
    grid = np.arange(truth.shape[1]) * patterns.DT
    xyz = np.stack([np.stack([np.interp(t[i], grid, truth[i, :, c]) for c in range(3)], -1) for i in range(n)])
    xyz[..., :2] += rng.normal(0, 2.5, (n, k, 2))
    mpd_n, mpd_e = 110_959.0, 90_164.0                 # metres per degree at 36 N, as traffic()
    lat0, lon0, _ = simulate.CENTRE
    ids = np.repeat([f"p{i:05d}" for i in range(n)], k)
    return pd.DataFrame({"traj_id": ids, "flight_id": ids, "t": t.ravel(), "lat": lat0 + xyz[..., 1].ravel() / mpd_n,
                         "lon": lon0 + xyz[..., 0].ravel() / mpd_e, "alt": xyz[..., 2].ravel()})


def run(root: Path, feed: Path, feed_s: float) -> dict:
    env = {**os.environ, "PYTHONPATH": str(root)}
    out = subprocess.run([sys.executable, "-c", CHILD, str(feed), str(feed_s)], env=env, cwd=root, check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, help="a worktree of the earlier commit (none: this checkout only)")
    ap.add_argument("--uavs", default="2000,10000")
    ap.add_argument("--feed-s", type=float, default=60.0)
    ap.add_argument("--pattern", default="straight,patterns")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--per-km2", default="4", help="densities, UAVs per km^2 (default 4: one per 0.25 km^2)")
    ap.add_argument("--out", type=Path, default=Path("reports/results/speed/follow_alternate.json"))
    args = ap.parse_args()
    base = None if args.baseline is None else subprocess.run(
        ["git", "-C", str(args.baseline), "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
        check=True).stdout.strip()
    codes = [("after", ROOT)] if base is None else [("before", args.baseline), ("after", ROOT)]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for pattern, density, n in itertools.product(args.pattern.split(","), map(float, args.per_km2.split(",")),
                                                     map(int, args.uavs.split(","))):
            df = (traffic if pattern == "straight" else pattern_traffic)(n, args.feed_s, per_km2=density)
            feed = Path(tmp) / f"{pattern}_{n}_{density:g}.sbs"
            feed.write_text("".join(line + "\n" for line in sbs.to_sbs(df, callsign_every=10 ** 9)))
            for rep, (code, root) in itertools.product(range(args.repeats), codes):
                row = {"pattern": pattern, "per_km2": density, "uavs": n, "code": code, "repeat": rep,
                       **run(root, feed, args.feed_s)}
                rows.append(row)
                print(json.dumps(row), flush=True)
    out = {"made": code_version(), "baseline": base, "feed_s": args.feed_s, "rows": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(pd.DataFrame(rows).to_string(index=False))


if __name__ == "__main__":
    main()
