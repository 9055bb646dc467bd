"""Detectors judged on thousands of pattern encounters, as open-loop detect-and-avoid alerting evaluations are.

Each set is ``--per-seed`` encounters (default 500) from each of its seeds of
:data:`rlstm_utils.encounters.generator.SEEDS`: validation 2001-2002, test 3001-3002 (1,000 each).
:mod:`rlstm_utils.encounters.pattern_study` runs every detector once per feed, chooses the operating
points on the validation encounters and reports the test encounters at them; the tables go to ``--out``
with a manifest (commit, date, machine, wall time).

The second part (``--part errors``) measures, on the flights of test seed 3001, each predictor's error
against look-ahead 10-120 s and the coverage of its spread's 90 % region per flight pattern
(:func:`rlstm_utils.encounters.coverage.by_pattern`), calibrated at those look-aheads on follow's
calibration flights and, apart, on validation seed 2001's encounter flights.

    python benchmarks/encounters.py [--per-seed 500] [--out reports/results/encounters] [--no-learned]
                                    [--part alerts|errors|all]
"""
from __future__ import annotations

import argparse
import json
import logging
import shutil
import time
from pathlib import Path

import pandas as pd

from rlstm_utils.core.provenance import code_version
from rlstm_utils.encounters import alert_classes, generator
from rlstm_utils.encounters import pattern_study as study


def _learned() -> list:
    """Chapter 6's online mixture (what ``follow --learned`` runs) and chapter 8's look-ahead network."""
    from rlstm_utils.encounters import lookahead_spread
    from rlstm_utils.studies import default_model
    from rlstm_utils.surveillance.mixture_adapter import MixtureAdapter

    mix = MixtureAdapter(default_model.load_default_mixture("at"))
    return [mix, lookahead_spread.load_default()]   # the network with its spread


VERSION = code_version()


def provenance(out: Path, part: str, **extra) -> None:
    """Add this part's provenance to ``out``/manifest.json (:data:`VERSION`, read when the run started)."""
    path = out / "manifest.json"
    manifest = json.loads(path.read_text()) if path.exists() else {}
    manifest[part] = {**VERSION, **extra}
    path.write_text(json.dumps(manifest, indent=1))


def errors(out: Path, per_seed: int, learned) -> None:
    """Error against look-ahead and coverage per pattern, on test seed 3001's flights: every predictor on the same
    (flight, time) pairs, the reports from each flight's 15th on (where the look-ahead network takes over).
    Coverage twice: of the spread calibrated at these look-aheads on follow's calibration flights (uav-sim, as
    follow calibrates its probe), in ``errors_by_pattern.csv``; and of one calibrated on validation seed 2001's
    encounter flights, in ``coverage_validation_calibrated.csv`` (the best a marginal calibration can do here)."""
    from rlstm_utils.encounters import coverage
    from rlstm_utils.predictors.lookahead import PRIOR_POINTS
    from rlstm_utils.surveillance import calibration, predict
    from rlstm_utils.surveillance.uncertainty import calibrate_spread

    t_start = time.perf_counter()
    df, _ = generator.draw(per_seed, generator.SEEDS["test"][0])
    val, _ = generator.draw(per_seed, generator.SEEDS["validation"][0])
    rows, again = [], []
    models = [predict.motion(m) for m in study.MOTION] + list(learned or [])
    for model in models:
        t0 = time.perf_counter()
        saved = out / "calibration" / f"spread_{model.name}_to120s.json"
        spread = calibration.spread_for(model, saved, lags=coverage.LAGS)
        rows.append(coverage.by_pattern(model, df, coverage.LAGS, spread, from_report=PRIOR_POINTS))
        on_val = calibrate_spread(model, val, coverage.LAGS, spread.level)
        again.append(coverage.by_pattern(model, df, coverage.LAGS, on_val, from_report=PRIOR_POINTS))
        print(f"  errors {model.name}: {time.perf_counter() - t0:.0f} s", flush=True)
    pd.concat(rows, ignore_index=True).to_csv(out / "errors_by_pattern.csv", index=False)
    cols = ["mission", "lag_s", "n", "predictor", "coverage_h", "coverage_v", "level"]
    pd.concat(again, ignore_index=True)[cols].to_csv(out / "coverage_validation_calibrated.csv", index=False)
    provenance(out, "errors", per_seed=per_seed, seed=generator.SEEDS["test"][0], from_report=PRIOR_POINTS,
               validation_seed=generator.SEEDS["validation"][0], wall_s=round(time.perf_counter() - t_start, 1))


def alerts(out: Path, per_seed: int, learned) -> None:
    t_start = time.perf_counter()
    work = out / "feeds"
    work.mkdir(exist_ok=True)
    sets = {name: study.feeds(name, per_seed, work) for name in ("validation", "test")}
    dets = list(study.detectors(learned=learned))
    runs, times = study.run(sets, dets, out / "calibration", log=lambda s: print(s, flush=True))
    result = study.evaluate(runs, [label for label, _ in dets])
    for name in ("curves", "points", "patterns", "warnings"):
        result[name].to_csv(out / f"{name}.csv", index=False)
    times.to_csv(out / "run_times.csv", index=False)
    pd.concat([tr.assign(set=name) for name, fs in sets.items() for _, tr in fs]).drop(
        columns=["a_hex", "b_hex"]).to_csv(out / "encounters.csv", index=False)
    shutil.rmtree(work)
    seeds = {k: list(generator.SEEDS[k]) for k in ("validation", "test")}
    provenance(out, "alerts", per_seed=per_seed, seeds=seeds,
               chosen_on_validation=result["chosen"], kf_incorrect_rate_budget=result["budget"],
               wall_s=round(time.perf_counter() - t_start, 1))
    cols = ["detector", "p_alert", "t_req_s", "losses", *alert_classes.LOSS_CLASSES, "failed", "failed_vs_kf",
            "incorrect", "incorrect_rate", "neighbour_alerts", "jitter_mean", "warning_s_p50"]
    print(result["points"][cols].to_string(index=False))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-seed", type=int, default=500)
    ap.add_argument("--out", type=Path, default=Path("reports/results/encounters"))
    ap.add_argument("--no-learned", action="store_true", help="leave out the learned predictors (mix, lookahead)")
    ap.add_argument("--part", choices=("alerts", "errors", "all"), default="all")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    (args.out / "calibration").mkdir(parents=True, exist_ok=True)
    learned = None if args.no_learned else _learned()
    t0 = time.perf_counter()
    if args.part in ("alerts", "all"):
        alerts(args.out, args.per_seed, learned)
    if args.part in ("errors", "all"):
        errors(args.out, args.per_seed, learned)
    print(f"{time.perf_counter() - t0:.0f} s; tables in {args.out}")


if __name__ == "__main__":
    main()
