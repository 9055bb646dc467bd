"""A flight pattern held out: the look-ahead network trained without it, scored on encounters with it.

:mod:`rlstm_utils.evidence.leave_out`: the network, its spread and the tuned baselines fitted without every
encounter that has a flight of ``--pattern`` (default ``survey``); operating points chosen on the
validation encounters without it (``--per-seed`` drawn per validation seed); the frozen test seed's
encounters with it (of ``--draw`` drawn) scored once, with the shipped network (which saw the pattern), the
held-out network gated by its hindcast (:mod:`rlstm_utils.predictors.hindcast`) and BlueSky's detector beside;
``--detectors`` adds detectors to a set scored before (the Kalman filter rerun as the reference). Tables
``without-<pattern>_*.csv`` and the results log in ``--out``.

    python benchmarks/leave_out.py [--pattern survey] [--draw 1500] [--per-seed 500] [--detectors ...] [--again]
"""
from __future__ import annotations

import argparse
import logging
import shutil
import time
from pathlib import Path

from rlstm_utils.core.provenance import code_version
from rlstm_utils.encounters import lookahead_spread
from rlstm_utils.encounters import pattern_study as ps
from rlstm_utils.evidence import leave_out, results_log, study
from rlstm_utils.predictors.hindcast import Hindcast

VERSION = code_version()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pattern", default=leave_out.PATTERN)
    ap.add_argument("--draw", type=int, default=1500, help="test encounters drawn (those with the pattern are kept)")
    ap.add_argument("--per-seed", type=int, default=500, help="validation encounters drawn per validation seed")
    ap.add_argument("--out", type=Path, default=Path("reports/results/encounters"))
    ap.add_argument("--detectors", default="", help="only these (comma-separated; the Kalman filter always runs "
                    "beside as the reference); default: every detector")
    ap.add_argument("--again", action="store_true", help="score the test set even if the log holds these detectors")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    t_start = time.perf_counter()
    name = f"without-{args.pattern}"
    set_name = f"{name}-{leave_out.SEED}"
    held_out = leave_out.network(args.pattern, log_fn=logging.getLogger("train").info)
    from rlstm_utils.studies import default_model
    from rlstm_utils.surveillance.mixture_adapter import MixtureAdapter

    mix = MixtureAdapter(default_model.load_default_mixture("at"))     # chapter 6's: never trained on the generator
    learned = [mix, lookahead_spread.load_default(), held_out, Hindcast(held_out)]
    dets = list(ps.detectors(motion=ps.MOTION, learned=learned, radius=False))
    try:
        dets, keys = study.select(dets, args.detectors, lambda: study.tuned_detectors(
            args.out / "calibration", tag=f"_no_{args.pattern}", exclude=(args.pattern,)))
    except ValueError as exc:
        ap.error(str(exc))
    labels = [lb for lb, _ in dets]
    done = results_log.scored(args.out / "log.jsonl", set_name, keys)
    new = [d for d in keys if d not in done]
    if not new and not args.again:
        print(f"skipped: {set_name} was already scored with {', '.join(done)} as they are now (--again: anyway)")
        return
    again = bool(done) and args.again
    work = args.out / f"feeds_{name}"
    work.mkdir(parents=True, exist_ok=True)
    test = leave_out.test_feeds(args.draw, work, args.pattern)
    print(f"{set_name}: {sum(len(t) for _, t in test)} encounters with {args.pattern}, "
          f"{sum(int(t.los.sum()) for _, t in test)} losses of separation", flush=True)
    val = leave_out.validation_feeds(args.per_seed, work, args.pattern)
    runs, times = ps.run({"validation": val, name: test}, dets, args.out / "calibration",
                         log=lambda s: print(s, flush=True))
    chosen = study.validation_points(runs, labels)
    curves = args.out / f"{name}_validation_curves.csv"
    study.merged(curves, chosen["curves"]).to_csv(curves, index=False)
    points = study.score_and_publish(args.out, name, set_name, test, runs, times, chosen, labels, keys, again,
                                     VERSION, dict(pattern=args.pattern, drawn=args.draw,
                                                   validation_per_seed=args.per_seed,
                                                   network=held_out.net.info.get("sources")),
                                     log_only=None if args.again else new)
    times.to_csv(args.out / f"{name}_run_times.csv", index=False)
    shutil.rmtree(work)
    print(f"\n{set_name}\n{points[study.SHOWN].round(3).to_string(index=False)}")
    print(f"{time.perf_counter() - t_start:.0f} s; tables in {args.out}")


if __name__ == "__main__":
    main()
