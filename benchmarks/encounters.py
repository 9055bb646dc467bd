"""Detectors judged on thousands of pattern encounters, as open-loop detect-and-avoid alerting evaluations are.

Each set is ``--per-seed`` encounters (default 500) from each of its seeds of
:data:`rlstm_utils.surveillance.encounter_model.SEEDS`: validation 2001-2002, test 3001-3002 (1,000 each).
Every detector runs ``follow``'s service once per feed with the probability probe recording at the lowest
threshold (:mod:`rlstm_utils.surveillance.operating`); every threshold is then replayed exactly. The
radius probe (bare minima, and 90 % radii) runs once per feed for comparison.

Operating points are chosen on the validation encounters only: the Kalman filter's at the fewest failed
(missed + late + short at 15 s) plus incorrect alerts; every other detector's at the fewest failed alerts
with no more incorrect alerts per encounter than the Kalman filter's point. The test encounters only
report: at those points, per detector and per flight pattern, with required warnings of 15 s and 25 s.

    python benchmarks/encounters.py [--per-seed 500] [--out reports/results/encounters] [--no-learned]
"""
from __future__ import annotations

import argparse
import json
import logging
import platform
import subprocess
import time
from datetime import date
from pathlib import Path

import pandas as pd

from rlstm_utils.surveillance import alert_classes, encounter_model, operating, sbs

PROBABILITY = ("cv", "kf", "imm")            # motion models with the probability probe
RADIUS = (("kf bare minima", 0.0), ("kf radius 0.9", 0.9))
PATTERNS = ("transit", "survey", "orbit", "inspection", "delivery", "hover")


def _learned():
    from rlstm_utils.studies import beyond
    from rlstm_utils.surveillance.mixture import MixtureAdapter

    return MixtureAdapter(beyond.load_default_mixture("at"))


def feeds(name: str, per_seed: int, folder: Path) -> list[tuple[Path, pd.DataFrame]]:
    out = []
    for seed in encounter_model.SEEDS[name]:
        df, truth = encounter_model.draw(per_seed, seed)
        path = folder / f"{name}_{seed}.sbs"
        sbs.write_sbs(df, path)
        out.append((path, truth))
    return out


def detectors(learned):
    for m in PROBABILITY:
        yield m, dict(predictor=m)
    if learned is not None:
        yield learned.name, dict(predictor="cv", learned=learned)
    for label, level in RADIUS:
        yield label, dict(predictor="kf", probe="radius", level=level)


def run_all(sets: dict, learned, folder: Path) -> dict:
    """(set, detector) -> list of (events or records, truth) per feed, and the wall time of each run."""
    out, times = {}, []
    for name, fs in sets.items():
        for label, kw in detectors(learned):
            runs = []
            for path, truth in fs:
                t0 = time.perf_counter()
                events, records, summary = operating.record(path, calibration=folder / f"radius_{label}.json", **kw)
                times.append({"set": name, "detector": label, "feed": path.name, "wall_s": time.perf_counter() - t0,
                              "reports": summary["reports"]})
                runs.append((events if kw.get("probe", "probability") == "probability" else records, truth))
                print(f"  {name} {label} {path.name}: {times[-1]['wall_s']:.0f} s", flush=True)
            out[name, label] = runs
    return out, pd.DataFrame(times)


def _tables(runs, p, t_req):
    return pd.concat([operating.table(operating.replay(ev, p) if p is not None else ev, tr, t_req) for ev, tr in runs],
                     ignore_index=True)


def per_pattern(tables: pd.DataFrame, truths) -> pd.DataFrame:
    """:func:`.operating.scores` of the encounters in which one UAV flies each pattern."""
    enc = pd.concat(truths)
    rows = []
    for pat in PATTERNS:
        m = (tables.pattern_a == pat) | (tables.pattern_b == pat)
        n = int(((enc.pattern_a == pat) | (enc.pattern_b == pat)).sum())
        rows.append({"pattern": pat, **operating.scores(tables[m], n)})
    return pd.DataFrame(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-seed", type=int, default=500)
    ap.add_argument("--out", type=Path, default=Path("reports/results/encounters"))
    ap.add_argument("--no-learned", action="store_true", help="leave out chapter 6's learned mixture")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    args.out.mkdir(parents=True, exist_ok=True)
    work = args.out / "feeds"
    work.mkdir(exist_ok=True)
    t_start = time.perf_counter()
    learned = None if args.no_learned else _learned()
    sets = {name: feeds(name, args.per_seed, work) for name in ("validation", "test")}
    runs, times = run_all(sets, learned, work)
    labels = [label for label, _ in detectors(learned)]
    prob_labels = [lb for lb in labels if lb not in dict(RADIUS)]

    curves = []
    for name in sets:
        for label in prob_labels:
            for t_req in (15.0, 25.0):
                c = operating.sweep(runs[name, label], t_req=t_req)
                curves.append(c.assign(set=name, detector=label, t_req_s=t_req))
    curves = pd.concat(curves, ignore_index=True)
    val = curves[(curves.set == "validation") & (curves.t_req_s == 15.0)]
    kf = val[val.detector == "kf"].assign(cost=lambda c: c.failed + c.incorrect)
    kf_p = float(kf[kf.cost == kf.cost.min()].p_alert.max())
    budget = float(kf[kf.p_alert == kf_p].incorrect_rate.iloc[0])
    chosen = {lb: (kf_p if lb == "kf" else operating.choose(val[val.detector == lb], budget)) for lb in prob_labels}

    rows, patterns, warnings = [], [], []
    for label in labels:
        p = chosen.get(label)
        for t_req in (15.0, 25.0):
            tab = _tables(runs["test", label], p, t_req)
            n = sum(len(tr) for _, tr in runs["test", label])
            rows.append({"detector": label, "p_alert": p, "t_req_s": t_req, **operating.scores(tab, n),
                         "neighbour_alerts": int(((tab.planned == "neighbours") & (tab.jitter > 0)).sum())})
            if t_req == 15.0:
                patterns.append(per_pattern(tab, [tr for _, tr in runs["test", label]]).assign(detector=label))
                w = tab[tab.los].warning_s
                warnings.append(pd.DataFrame({"detector": label, "warning_s": w.values}))
    operating_points = pd.DataFrame(rows)
    kf_failed = operating_points.query("detector == 'kf' and t_req_s == 15").failed.iloc[0]
    operating_points["failed_vs_kf"] = operating_points.failed / max(kf_failed, 1)

    curves.to_csv(args.out / "curves.csv", index=False)
    operating_points.to_csv(args.out / "operating_points.csv", index=False)
    pd.concat(patterns).to_csv(args.out / "patterns.csv", index=False)
    pd.concat(warnings).to_csv(args.out / "warning_times.csv", index=False)
    times.to_csv(args.out / "run_times.csv", index=False)
    truth = pd.concat([tr.assign(set=name) for name, fs in sets.items() for _, tr in fs])
    truth.drop(columns=["a_hex", "b_hex"]).to_csv(args.out / "encounters.csv", index=False)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    (args.out / "manifest.json").write_text(json.dumps({
        "commit": commit, "date": date.today().isoformat(), "machine": platform.processor() or platform.machine(),
        "per_seed": args.per_seed, "seeds": {k: list(v) for k, v in encounter_model.SEEDS.items() if k != "train"},
        "chosen_on_validation": chosen, "kf_incorrect_rate_budget": budget,
        "wall_s": round(time.perf_counter() - t_start, 1)}, indent=1))
    for f in work.glob("*"):
        f.unlink()
    work.rmdir()
    cols = ["detector", "p_alert", "t_req_s", "losses", *alert_classes.LOSS_CLASSES, "failed", "failed_vs_kf",
            "incorrect", "incorrect_rate", "neighbour_alerts", "jitter_mean", "warning_s_p50"]
    print(operating_points[cols].to_string(index=False))
    print(f"{time.perf_counter() - t_start:.0f} s; tables in {args.out}")


if __name__ == "__main__":
    main()
