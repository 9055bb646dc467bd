"""Dense traffic in one cell: N UAVs inside one 2 km sub-airspace, the probability probe, peak memory.

Every UAV drifts at 0-3 m/s from a random point of a 1 km square and reports every 2 s for ``--seconds``;
all pairs are candidates (~N^2 / 2). The probe evaluates them ``--chunk`` pairs at a time
(:data:`rlstm_utils.surveillance.service.PAIR_CHUNK` by default), so its working set is bounded by the chunk,
not by N^2; past :data:`~rlstm_utils.surveillance.service.MAX_KEPT` pairs within reach of a conflict in one batch
the service refuses in one line (a CapacityError). Prints and writes (``--out``) the wall time, the pairs probed,
the most kept in one batch, the alerts opened and the peak resident memory (one process per run: ``ru_maxrss``).

    python benchmarks/dense_cell.py --uavs 5000 [--seconds 12] [--chunk 50000]
"""
from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

import numpy as np

from rlstm_utils.core.errors import CapacityError
from rlstm_utils.core.provenance import code_version
from rlstm_utils.feeds.sbs import Position
from rlstm_utils.surveillance import predict, service
from rlstm_utils.surveillance.service import Service, ServiceConfig
from rlstm_utils.surveillance.tracks import Grid, TrackConfig
from rlstm_utils.surveillance.uncertainty import Spread

ORIGIN = (36.0, 120.0)
SPREAD = Spread(lags=(2.0, 10.0, 40.0), horizontal=(1.5, 2.0, 3.0), vertical=(1.5, 2.0, 3.0), level=0.9)


def reports(n: int, seconds: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    grid = Grid(2000.0, ORIGIN)
    x0, y0 = rng.uniform(-500, 500, n), rng.uniform(-500, 500, n)
    v = rng.uniform(0, 3, (n, 2)) * rng.choice([-1, 1], (n, 2))
    alt = rng.uniform(60, 120, n)
    phase = rng.uniform(0, 2, n)
    for t in np.arange(0.0, seconds, 2.0):
        order = np.argsort(phase)
        for k in order:
            tk = t + phase[k]
            lat, lon = grid.latlon(x0[k] + v[k, 0] * tk, y0[k] + v[k, 1] * tk)
            yield Position(f"{k:06X}", 1.767e9 + tk, float(lat), float(lon), float(alt[k]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--uavs", type=int, default=5000)
    ap.add_argument("--seconds", type=float, default=12.0)
    ap.add_argument("--chunk", type=int, default=service.PAIR_CHUNK)
    ap.add_argument("--max-kept", type=int, default=service.MAX_KEPT, help="pairs kept per batch at most")
    ap.add_argument("--out", type=Path, default=Path("reports/results/dense"), help="folder of the results (one file "
                                                                                      "per size)")
    args = ap.parse_args()
    svc = Service(ServiceConfig(tracks=TrackConfig(grid_m=2000.0), probe="probability", status_every_s=0),
                  motion=predict.motion("kf"), spread={"kf": SPREAD}, origin=ORIGIN)
    svc.pair_chunk, svc.max_kept = args.chunk, args.max_kept
    t0 = time.perf_counter()
    refused = None
    try:
        for rec in reports(args.uavs, args.seconds):
            svc.step(rec)
        svc.finish()
    except CapacityError as exc:                 # denser than the service holds: the one line it gives
        refused = str(exc)
    wall = time.perf_counter() - t0
    out = {**code_version(), "uavs": args.uavs, "seconds": args.seconds, "chunk": args.chunk,
           "wall_s": round(wall, 1), "probed_pairs": int(svc.stats["probed_pairs"]),
           "kept_pairs_max": int(svc.stats["kept_pairs_max"]),
           "alerts_opened": int(svc.alerts.counts["new"]), "alerts_open_at_end": len(svc.alerts.open),
           "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 0), "refused": refused,
           "max_kept": svc.max_kept}
    print(json.dumps(out))
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / f"uavs_{args.uavs}.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
