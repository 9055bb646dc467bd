"""Correlated errors for UAVs moving alike (``follow --pair-correlation``), judged as the encounter benchmark judges.

The Kalman filter's probability probe with the pair correlation ``rho`` at 0 (independent errors, the default)
and at each ``--rho``, on the encounter benchmark's validation and test encounters
(:mod:`rlstm_utils.encounters.pattern_study`): curves on both, the Kalman filter's operating point at rho 0
chosen on validation as the benchmark chooses it, every other setting's at the fewest failures within that point's
incorrect alerts per validation encounter; the test encounters at those points only. Tables to ``--out``.

    python benchmarks/pair_correlation.py [--per-seed 500] [--rho 0.5,0.8,0.95]
                                          [--out reports/results/encounters/pair_correlation]
"""
from __future__ import annotations

import argparse
import json
import logging
import shutil
import time
from pathlib import Path

from rlstm_utils.core.provenance import code_version
from rlstm_utils.encounters import pattern_study as study


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-seed", type=int, default=500)
    ap.add_argument("--rho", default="0.5,0.8,0.95")
    ap.add_argument("--out", type=Path, default=Path("reports/results/encounters/pair_correlation"))
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    version, t0 = code_version(), time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    work = args.out / "feeds"
    work.mkdir(exist_ok=True)
    sets = {name: study.feeds(name, args.per_seed, work) for name in ("validation", "test")}
    dets = [("kf", dict(predictor="kf"))] + [(f"kf rho {r}", dict(predictor="kf", pair_correlation=float(r)))
                                             for r in args.rho.split(",")]
    runs, times = study.run(sets, dets, args.out, log=lambda s: print(s, flush=True))
    result = study.evaluate(runs, [label for label, _ in dets])
    for name in ("curves", "points", "patterns"):
        result[name].to_csv(args.out / f"{name}.csv", index=False)
    shutil.rmtree(work)
    (args.out / "manifest.json").write_text(json.dumps({
        **version, "per_seed": args.per_seed, "rho": args.rho, "chosen_on_validation": result["chosen"],
        "kf_incorrect_rate_budget": result["budget"], "wall_s": round(time.perf_counter() - t0, 1)}, indent=1) + "\n")
    cols = ["detector", "p_alert", "t_req_s", "losses", "correct", "short", "late", "missed", "failed", "incorrect",
            "neighbour_alerts", "warning_s_p50"]
    print(result["points"][cols].to_string(index=False))


if __name__ == "__main__":
    main()
