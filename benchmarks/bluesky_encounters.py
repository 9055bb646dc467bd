"""Detectors on encounters flown by BlueSky, a simulator that none of them was trained or tuned on.

The operating points are chosen on the project generator's validation encounters (``--per-seed`` from each
validation seed, as ``benchmarks/encounters.py`` does); the frozen BlueSky test set
(:data:`rlstm_utils.evidence.bluesky_set.SEEDS`, ``--encounters`` per seed) is then scored once at those
points, with BlueSky's own conflict detection on the same feed as a peer. The Kalman filter and the IMM also
run tuned (``kf-tuned``, ``imm-tuned``: settings and spread fitted on the look-ahead network's training seeds,
:mod:`rlstm_utils.evidence.tuned`). Tables go to ``--out``
(``bluesky_points.csv``, ``bluesky_missions.csv``, ``bluesky_reliability.csv``, ``bluesky_encounters.csv``,
``bluesky_validation_curves.csv``) with a manifest, and one line per detector to the results log
``log.jsonl`` there; a detector already scored on the set as it is now is refused unless ``--again``.

    python benchmarks/bluesky_encounters.py [--encounters 600] [--per-seed 500] [--no-learned] [--again]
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
from rlstm_utils.encounters import pattern_study as ps
from rlstm_utils.evidence import bluesky_set, peer, results_log, study, tuned
from rlstm_utils.feeds.sbs import DEFAULT_BASE

VERSION = code_version()


def _learned() -> list:
    from rlstm_utils.encounters import lookahead_spread
    from rlstm_utils.studies import beyond
    from rlstm_utils.surveillance.mixture_adapter import MixtureAdapter

    return [MixtureAdapter(beyond.load_default_mixture("at")), lookahead_spread.load_default()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--encounters", type=int, default=600, help="BlueSky encounters per test seed")
    ap.add_argument("--per-seed", type=int, default=500, help="validation encounters per validation seed")
    ap.add_argument("--out", type=Path, default=Path("reports/results/encounters"))
    ap.add_argument("--no-learned", action="store_true", help="leave out the learned predictors (mix, lookahead)")
    ap.add_argument("--again", action="store_true", help="score the test set even if the log holds these detectors")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    t_start = time.perf_counter()
    learned = None if args.no_learned else _learned()
    dets = list(ps.detectors(motion=ps.MOTION, learned=learned, radius=False))
    print("tuning the motion models on the look-ahead network's training seeds", flush=True)
    for name, (settings, spread) in tuned.save(tuned.tune(), args.out / "calibration").items():
        dets.append((f"{name}-tuned", dict(predictor=name, extra=("--motion-params", str(settings)), spread=spread)))
    labels = [lb for lb, _ in dets]
    test_set = "bluesky-" + "-".join(map(str, bluesky_set.SEEDS["test"]))
    keys = {lb: study.detector_key(lb, kw) for lb, kw in dets}
    keys[study.PEER] = study.detector_key(study.PEER)
    log_path = args.out / "log.jsonl"
    again = results_log.check_unscored(log_path, test_set, keys, args.again)    # before the test set is drawn

    work = args.out / "feeds_bluesky"
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    test = study.feeds(args.encounters, work)
    fly_s = time.perf_counter() - t0
    print(f"BlueSky flew {sum(len(t) for _, t in test)} encounters in {fly_s:.0f} s: "
          f"{sum(int(t.los.sum()) for _, t in test)} losses of separation", flush=True)
    val = ps.feeds("validation", args.per_seed, work)
    runs, times = ps.run({"validation": val, "bluesky": test}, dets, args.out / "calibration",
                         log=lambda s: print(s, flush=True))
    chosen = study.validation_points(runs, labels)
    peer_records, peer_timing = [], []
    for path, _ in test:
        t0 = time.perf_counter()
        records, timing = peer.detect(path)
        peer_records.append(records)
        peer_timing.append({**timing, "wall_s": round(time.perf_counter() - t0, 2), "feed": path.name})
    result = study.score({lb: runs["bluesky", lb] for lb in labels}, chosen["chosen"], peer_records,
                         [t for _, t in test], DEFAULT_BASE.timestamp())
    points = result["points"]
    follow_s = times[times.set == "bluesky"].groupby("detector").wall_s.sum()
    points["run_wall_s"] = [follow_s.get(d, sum(t["wall_s"] for t in peer_timing)) for d in points.detector]
    points["brier"] = [result["brier"].get(d) for d in points.detector]
    points.to_csv(args.out / "bluesky_points.csv", index=False)
    result["missions"].to_csv(args.out / "bluesky_missions.csv", index=False)
    result["reliability"].to_csv(args.out / "bluesky_reliability.csv", index=False)
    chosen["curves"].to_csv(args.out / "bluesky_validation_curves.csv", index=False)
    pd.concat([t for _, t in test]).drop(columns=["a_hex", "b_hex"]).to_csv(args.out / "bluesky_encounters.csv",
                                                                            index=False)
    times.to_csv(args.out / "bluesky_run_times.csv", index=False)
    shutil.rmtree(work)
    manifest_path = args.out / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    manifest["bluesky"] = {**VERSION, "test_set": test_set, "encounters_per_seed": args.encounters,
                           "validation_per_seed": args.per_seed,
                           "validation_seeds": list(ps.generator.SEEDS["validation"]),
                           "chosen_on_validation": chosen["chosen"], "kf_incorrect_rate_budget": chosen["budget"],
                           "bluesky_fly_s": round(fly_s, 1), "peer": peer_timing,
                           "wall_s": round(time.perf_counter() - t_start, 1)}
    manifest_path.write_text(json.dumps(manifest, indent=1))
    rows = [{**VERSION, "set": test_set, "detector": r["detector"], "detector_key": keys[r["detector"]], "again": again,
             **{k: None if pd.isna(v) else v for k, v in r.items() if k != "detector"}}
            for r in points.to_dict("records")]
    results_log.append(log_path, rows)
    cols = ["detector", "p_alert", "losses", "failed", "failed_lo", "failed_hi", "incorrect", "incorrect_lo",
            "incorrect_hi", "vs_ref", "vs_ref_lo", "vs_ref_hi", "mcnemar_p", "brier"]
    print(points[cols].round(3).to_string(index=False))
    print(f"{time.perf_counter() - t_start:.0f} s; tables in {args.out}")


if __name__ == "__main__":
    main()
