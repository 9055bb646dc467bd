"""Detectors on encounters that none of them was trained or tuned on: BlueSky's, and held-out generator families.

The operating points are chosen on the project generator's validation encounters (``--per-seed`` from each
validation seed, as ``benchmarks/encounters.py`` does). Then each frozen test set of ``--sets`` is scored once
at those points, with BlueSky's own conflict detection on the same feed as a peer:

* ``bluesky``: ``--encounters`` encounters flown by BlueSky (:mod:`rlstm_utils.evidence.bluesky_set`);
* ``sparse``, ``noisy``: ``--encounters`` of the generator with its ADS-B parameters beyond every training and
  validation range (:mod:`rlstm_utils.evidence.families`).

The Kalman filter and the IMM also run tuned (``kf-tuned``, ``imm-tuned``: settings and spread fitted on the
look-ahead network's training seeds, :mod:`rlstm_utils.evidence.tuned`). Tables go to ``--out``
(``<set>_points.csv``, ``<set>_missions.csv``, ``<set>_reliability.csv``, ``<set>_encounters.csv``,
``ood_validation_curves.csv``) with a manifest, and one line per detector and set to the results log
``log.jsonl`` there; a set already scored with the detectors as they are now is skipped unless ``--again``.
``--detectors`` adds detectors to sets scored before: the Kalman filter runs again beside them as the
reference (its line is not logged again), and the sets' tables keep the other detectors' rows.

    python benchmarks/ood_encounters.py [--sets bluesky,sparse,noisy] [--encounters 600] [--per-seed 500]
                                        [--no-learned] [--detectors kf,lookahead-hindcast] [--again]
"""
from __future__ import annotations

import argparse
import logging
import shutil
import time
from pathlib import Path

from rlstm_utils.core.provenance import code_version
from rlstm_utils.encounters import pattern_study as ps
from rlstm_utils.evidence import bluesky_set, families, results_log, study

VERSION = code_version()
SETS = ("bluesky", *families.FAMILIES)


def _learned() -> list:
    from rlstm_utils.encounters import lookahead_spread
    from rlstm_utils.predictors.hindcast import Hindcast
    from rlstm_utils.studies import default_model
    from rlstm_utils.surveillance.mixture_adapter import MixtureAdapter

    net = lookahead_spread.load_default()
    return [MixtureAdapter(default_model.load_default_mixture("at")), net, Hindcast(net)]


def set_id(name: str) -> str:
    seeds = bluesky_set.SEEDS["test"] if name == "bluesky" else (families.SEEDS[name],)
    return f"{name}-" + "-".join(map(str, seeds))


def draw(name: str, n: int, folder: Path):
    return study.feeds(n, folder) if name == "bluesky" else families.feeds(name, n, folder)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default=",".join(SETS), help=f"test sets, comma-separated (of {', '.join(SETS)})")
    ap.add_argument("--encounters", type=int, default=600, help="encounters per test set")
    ap.add_argument("--per-seed", type=int, default=500, help="validation encounters per validation seed")
    ap.add_argument("--out", type=Path, default=Path("reports/results/encounters"))
    ap.add_argument("--no-learned", action="store_true", help="leave out the learned predictors (mix, lookahead)")
    ap.add_argument("--detectors", default="", help="only these (comma-separated; the Kalman filter, the reference, "
                    "always runs beside); default: every detector")
    ap.add_argument("--again", action="store_true", help="score a test set even if the log holds these detectors")
    args = ap.parse_args()
    sets = [s for s in args.sets.split(",") if s]
    unknown = sorted(set(sets) - set(SETS))
    if unknown:
        ap.error(f"--sets: unknown {unknown}; choose from {', '.join(SETS)}")
    logging.basicConfig(level=logging.WARNING)
    t_start = time.perf_counter()
    learned = None if args.no_learned else _learned()
    dets = list(ps.detectors(motion=ps.MOTION, learned=learned, radius=False))

    def tuned():
        print("tuning the motion models on the look-ahead network's training seeds", flush=True)
        return study.tuned_detectors(args.out / "calibration")

    try:
        dets, keys = study.select(dets, args.detectors, tuned)
    except ValueError as exc:
        ap.error(str(exc))
    labels = [lb for lb, _ in dets]
    log_path = args.out / "log.jsonl"
    todo, again, log_only = [], {}, {}
    for name in sets:                                  # before any test set is drawn
        done = results_log.scored(log_path, set_id(name), keys)
        new = [d for d in keys if d not in done]
        if not new and not args.again:
            print(f"skipped: {set_id(name)} was already scored with {', '.join(done)} as they are now; a test set "
                  "is scored once per detector change (--again scores it anyway, and the log says so)", flush=True)
            continue
        todo.append(name)
        again[name] = bool(done) and args.again
        log_only[name] = None if args.again else new    # a detector scored before runs again only as a reference
    if not todo:
        return
    work = args.out / "feeds_ood"
    work.mkdir(parents=True, exist_ok=True)
    tests, drawn_s = {}, {}
    for name in todo:
        t0 = time.perf_counter()
        tests[name] = draw(name, args.encounters, work)
        drawn_s[name] = round(time.perf_counter() - t0, 1)
        print(f"{set_id(name)}: {sum(len(t) for _, t in tests[name])} encounters in {drawn_s[name]:.0f} s, "
              f"{sum(int(t.los.sum()) for _, t in tests[name])} losses of separation", flush=True)
    val = ps.feeds("validation", args.per_seed, work)
    runs, times = ps.run({"validation": val, **tests}, dets, args.out / "calibration",
                         log=lambda s: print(s, flush=True))
    chosen = study.validation_points(runs, labels)
    curves = args.out / "ood_validation_curves.csv"
    study.merged(curves, chosen["curves"]).to_csv(curves, index=False)
    for name in todo:
        points = study.score_and_publish(args.out, name, set_id(name), tests[name], runs, times, chosen, labels,
                                         keys, again[name], VERSION,
                                         dict(validation_per_seed=args.per_seed, drawn_s=drawn_s[name],
                                              validation_seeds=list(ps.generator.SEEDS["validation"])),
                                         log_only=log_only[name])
        print(f"\n{set_id(name)}\n{points[study.SHOWN].round(3).to_string(index=False)}", flush=True)
    times.to_csv(args.out / "ood_run_times.csv", index=False)
    shutil.rmtree(work)
    print(f"{time.perf_counter() - t_start:.0f} s; tables in {args.out}")


if __name__ == "__main__":
    main()
