"""Time ``evaluate --horizons`` on the held-out real flights, step by step (docs/evaluate.md has the result).

Cleans ``heldout_real.csv`` (written by ``benchmarks/heldout_check.py``; written here when missing) with
evaluate's rules, builds evaluate's windows, and times the radii calibration, the truth rule and each
predictor's predictions at the look-aheads, then prints the table ``evaluate`` writes to horizons.csv.
The held-out flights are the final check: read the numbers, choose nothing from them.

    PYTHONPATH=. python benchmarks/horizons_heldout.py --out /tmp/heldout --horizons 10,30,60,120
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import pandas as pd

from rlstm_utils.cli.evaluate import lookahead_request
from rlstm_utils.core import validate
from rlstm_utils.core.config import EvalConfig
from rlstm_utils.data import cleaning, sources
from rlstm_utils.studies import evaluate, horizons


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="folder holding (or to hold) heldout_real.csv")
    ap.add_argument("--horizons", default="10,30,60,120")
    ap.add_argument("--models", default="mix,lookahead,cv,ca,kf,imm", help="predictors of positions at given times")
    args = ap.parse_args(argv)
    seconds = validate.horizons(args.horizons)
    csv = args.out / "heldout_real.csv"
    if not csv.exists():
        from heldout_check import write_sets

        write_sets(args.out)
    t0 = time.perf_counter()
    clean, _ = cleaning.clean(sources.read_csv(csv), cleaning.CleaningConfig(thin_every=1, min_points=18))
    win = evaluate.make_windows(clean, 15, 2, partial=True)
    t1 = time.perf_counter()
    predictors, radii = lookahead_request(EvalConfig(models=tuple(args.models.split(","))), seconds).predictors()
    t2 = time.perf_counter()
    horizons.targets(win, seconds)
    t3 = time.perf_counter()
    print(f"{clean.traj_id.nunique()} trajectories, {len(win)} points; read and cleaned in {t1 - t0:.1f} s, "
          f"radii of {len(predictors)} predictors in {t2 - t1:.1f} s, truth rule in {t3 - t2:.1f} s")
    for p in predictors:
        t = time.perf_counter()
        horizons.predictions(p, win, seconds)
        print(f"{p.name}: predictions at {len(seconds)} look-aheads in {time.perf_counter() - t:.1f} s")
    t = time.perf_counter()
    table = horizons.table(predictors, win, seconds, radii)
    print(f"the whole table in {time.perf_counter() - t:.1f} s")
    with pd.option_context("display.width", 200, "display.float_format", "{:.3g}".format):
        print(table.drop(columns=["kind", "level"]).to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
