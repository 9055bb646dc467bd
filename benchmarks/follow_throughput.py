"""``follow`` throughput: how many UAVs reporting every 2 s the service keeps up with, measured.

N UAVs fly straight lines at 8-25 m/s in a square airspace (density held at
about one UAV per 0.25 km^2), reporting every 2 s with jitter and GNSS noise.
Their SBS lines go through the whole chain -- parsing, online cleaning,
lockstep prediction, conflict probe of all pairs, alert book -- as fast as
possible. Reported per N: feed seconds handled per wall second (>= 1 keeps up
in real time), reports per second, and the latency per report (arrival to
published prediction and probe) and per batch. The load and the measurement are
:func:`rlstm_utils.encounters.scenario_study.traffic` and ``measure`` (chapter 7 runs them on a few sizes).

    python benchmarks/follow_throughput.py [--uavs 250,500,1000,2000,4000] [--feed-s 60] [--predictor cv]
        [--probe radius|probability] [--learned mix|lookahead|lookahead-hindcast]
"""
from __future__ import annotations

import argparse
import logging

import pandas as pd

from rlstm_utils.cli import follow
from rlstm_utils.data import simulate
from rlstm_utils.encounters.scenario_study import INTERVAL_S, measure
from rlstm_utils.surveillance import calibration, conflicts, predict


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--uavs", default="250,500,1000,2000,4000")
    p.add_argument("--feed-s", type=float, default=60.0, help="feed seconds simulated per size")
    p.add_argument("--predictor", default="cv")
    p.add_argument("--level", type=float, default=0.9, help="conformal level of the error radius")
    p.add_argument("--probe", default="radius", choices=("radius", "probability"))
    p.add_argument("--learned", default=None, choices=follow.LEARNED, help="also run a learned predictor")
    args = p.parse_args()
    logging.basicConfig(level=logging.WARNING)
    motion = predict.motion(args.predictor)
    radius = {motion.name: conflicts.calibrate(motion, simulate.simulate(40, seed=1000), level=args.level)}
    learned = follow.learned_predictor(args.learned)
    if learned is not None:
        radius[learned.name] = conflicts.calibrate(learned, simulate.simulate(40, seed=1000), level=args.level)
    spread = None
    if args.probe == "probability":
        spread = {p.name: calibration.spread_for(p) for p in (motion, learned) if p is not None}
    rows = [measure(int(n), args.feed_s, motion, radius, learned, spread) for n in args.uavs.split(",")]
    what = f"radius at {args.level:.0%}" if spread is None else "the probability probe"
    print(f"follow throughput, predictor {args.predictor}{' + ' + args.learned if learned else ''}, {what}, "
          f"reports every {INTERVAL_S:g} s, {args.feed_s:g} feed seconds per row")
    print(pd.DataFrame(rows).to_string(index=False))


if __name__ == "__main__":
    main()
