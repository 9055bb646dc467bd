"""Where a batch's time goes in ``follow``, by stage, at several numbers of UAVs (``cProfile``).

The load of ``follow_throughput.py`` (straight-flying UAVs at about one per 0.25 km^2, reporting every 2 s): its
SBS lines go through :meth:`Service.step` under ``cProfile``; each stage's time is the cumulative time of the
functions that do it -- parsing (``feeds.sbs``), tracks and online cleaning (``Tracks.add``, expiry), the network's
inputs (the windows, the resampling and rotation, the IMM prior: ``lookahead.features``), the network and its
spread (``Net``/``QuantileNet`` forward passes), the motion model's prediction, the spreads (``Service._scales``),
pair search (the candidate pairs), the probability of each pair, the alert book. Shares are of ``Service.step``'s
profiled time (the load's SBS lines are made before; profiling slows Python code more than NumPy's, so read the
shares, not the seconds; stages nest: "predict (all)" holds the network's). Beside it, the
network's roofline: its FLOPs and bytes per window against this machine's measured matrix-multiply peak on one
thread.

    python benchmarks/follow_profile.py [--uavs 2000,5000,10000] [--feed-s 30] [--learned lookahead]
        [--out reports/results/speed/follow_profile.json]
"""
from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import time
from pathlib import Path

import numpy as np

from rlstm_utils.cli import follow
from rlstm_utils.core.provenance import code_version
from rlstm_utils.encounters.scenario_study import measure
from rlstm_utils.surveillance import calibration, predict

# stage -> (file fragment, function name) pairs whose cumulative time is the stage's; the first match wins
STAGES = {
    "follow (all of Service.step)": [("surveillance/service.py", "step")],
    "parse (SBS)": [("feeds/sbs.py", "line")],
    "tracks and cleaning": [("surveillance/tracks.py", "add"), ("surveillance/tracks.py", "expire")],
    "windows from the rings": [("surveillance/tracks.py", "windows")],
    "predict (all)": [("surveillance/predict.py", "predict_tracks")],
    "network (all: inputs, forward, interpolation)": [("predictors/lookahead.py", "forward")],
    "network inputs (resampling, rotation, IMM prior)": [("predictors/lookahead.py", "local_features")],
    "network forward": [("predictors/lookahead.py", "__call__")],
    "network's spread": [("encounters/lookahead_spread.py", "scale")],
    "spreads (all)": [("surveillance/service.py", "_scales")],
    "probe (all)": [("surveillance/service.py", "_probe")],
    "pair search": [("surveillance/conflicts.py", "candidate_chunks")],
    "probability": [("surveillance/probability.py", "probe"), ("surveillance/probability.py", "motion_correlation")],
    "alert book": [("surveillance/conflicts.py", "observe"), ("surveillance/conflicts.py", "drop")],
}
TOTAL = "follow (all of Service.step)"


def stage_times(stats: pstats.Stats) -> dict:
    """Cumulative seconds per stage (the functions of :data:`STAGES`; a stage absent from the run: 0)."""
    out = {}
    for stage, wanted in STAGES.items():
        total = 0.0
        for (file, _, name), (_, _, _, cum, _) in stats.stats.items():
            if any(frag in file and name == fn for frag, fn in wanted):
                total += cum
        out[stage] = total
    return out


def peak_gflops(n: int = 1024, repeats: int = 5) -> float:
    """float32 matrix multiply, n x n, one thread (threadpoolctl), best of ``repeats``: GFLOP/s."""
    from threadpoolctl import threadpool_limits

    a = np.random.default_rng(0).standard_normal((n, n), dtype=np.float32)
    best = np.inf
    with threadpool_limits(1):
        for _ in range(repeats):
            t0 = time.perf_counter()
            a @ a
            best = min(best, time.perf_counter() - t0)
    return 2 * n ** 3 / best / 1e9


def roofline(net) -> dict:
    """FLOPs and bytes per window of the network's forward pass (its dense layers), and the measured peak: what
    the network's part of a batch could cost at best."""
    layers = [w for w, _ in net.weights]
    flops = sum(2 * w.shape[0] * w.shape[1] for w in layers)
    weight_bytes = sum(w.nbytes for w in layers)
    act_bytes = sum(4 * (w.shape[0] + w.shape[1]) for w in layers)
    return {"flops_per_window": int(flops), "weight_bytes": int(weight_bytes), "activation_bytes_per_window":
            int(act_bytes), "peak_gflops_1_thread": round(peak_gflops(), 1)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--uavs", default="2000,5000,10000")
    p.add_argument("--feed-s", type=float, default=30.0)
    p.add_argument("--predictor", default="kf")
    p.add_argument("--learned", default="lookahead", choices=follow.LEARNED)
    p.add_argument("--out", type=Path, default=Path("reports/results/speed/follow_profile.json"))
    args = p.parse_args()
    motion = predict.motion(args.predictor)
    learned = follow.learned_predictor(args.learned)
    spread = {q.name: calibration.spread_for(q) for q in (motion, learned) if q is not None}
    rows = []
    for n in (int(v) for v in args.uavs.split(",")):
        prof = cProfile.Profile()
        t0 = time.perf_counter()
        prof.enable()
        m = measure(n, args.feed_s, motion, {}, learned, spread)
        prof.disable()
        wall = time.perf_counter() - t0
        st = stage_times(pstats.Stats(prof))
        rows.append({"uavs": n, "profiled_wall_s": round(wall, 1), "follow_s": round(st[TOTAL], 1),
                     "realtime_factor_profiled": m["realtime_factor"],
                     "pairs_probed_per_batch": m.get("pairs_probed_per_batch"),
                     "share_of_follow": {k: round(v / st[TOTAL], 3) for k, v in st.items() if k != TOTAL}})
        print(json.dumps(rows[-1]), flush=True)
    net = getattr(learned, "net", None)
    out = {"made": code_version(), "feed_s": args.feed_s, "predictor": args.predictor, "learned": args.learned,
           "rows": rows, "roofline": roofline(net) if net is not None else None}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out["roofline"]))


if __name__ == "__main__":
    main()
