"""The radius probe against the probability probe on encounter scenarios: losses alerted, alerted >= 15 s
ahead, false alerts, and the alert classes of open-loop evaluations (correct, short, late, missed;
incorrect) at a required warning of 15 s and 25 s. Thresholds are chosen on validation seeds; the test
seeds (chapter 7's 7, 8, 9) only report. Not part of the test suite:
``python benchmarks/probe_compare.py [--out DIR]``."""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import pandas as pd

from rlstm_utils.encounters import alert_classes, scenario, scenario_study
from rlstm_utils.feeds import sbs

VALIDATION, TEST = (101, 102, 103, 104, 105, 106), (7, 8, 9)
P_GRID = (0.02, 0.05, 0.1, 0.2, 0.3, 0.5)


def detectors():
    yield "radius 0.9", 0.9, {}
    yield "radius 0", 0.0, {}
    for p in P_GRID:
        yield f"probability {p:g}", 0.9, dict(probe="probability", p_alert=p, p_clear=p / 4)


def run(seeds, folder: Path) -> pd.DataFrame:
    rows = []
    for s in seeds:
        df, truth = scenario.encounters(s)
        path = folder / f"enc{s}.sbs"
        sbs.write_sbs(df, path)
        for motion in ("cv", "kf"):
            for label, level, extra in detectors():
                r = scenario_study.follow(path, folder / f"seed{s}", motion, level, label=f"{motion} {label}",
                                          **extra, calibration_dir=folder / "calibration")
                totals, _ = scenario.score(r.alerts, truth)
                classes = {f"{k}_{t}s": v for t in (15, 25)
                           for k, v in alert_classes.rates(alert_classes.classify(r.alerts, truth, t_req=t)).items()
                           if k in (*alert_classes.LOSS_CLASSES, "incorrect")}
                rows.append({"seed": s, "predictor": motion, "probe": label, **totals, **classes})
    return pd.DataFrame(rows)


def summarise(t: pd.DataFrame) -> pd.DataFrame:
    cols = ["losses", "alerted", "alerted_by_warning", "false_alerts",
            *(f"{k}_{w}s" for w in (15, 25) for k in (*alert_classes.LOSS_CLASSES, "incorrect"))]
    g = t.groupby(["predictor", "probe"], sort=False)[cols].sum()
    g["missed_or_late"] = g.losses - g.alerted_by_warning
    return g.reset_index()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    folder = Path(tempfile.mkdtemp()) if args.out is None else args.out
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    for name, seeds in (("validation", VALIDATION), ("test", TEST)):
        table = summarise(run(seeds, folder))
        table.to_csv(folder / f"probe_{name}.csv", index=False)
        print(f"\n{name} seeds {seeds}:\n{table.to_string(index=False)}")
    print(f"\n{time.perf_counter() - t0:.0f} s; tables in {folder}")


if __name__ == "__main__":
    main()
