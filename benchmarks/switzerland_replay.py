"""A recorded day of en-route traffic replayed through ``follow``, its alerts scored against its own future positions.

The recording is ``traffic``'s sample collection ``switzerland`` (1,244 flights of 2018-08-01 over Switzerland,
one report every 10 s, all above FL300; in no dataset of the project: nothing is trained or tuned on it).
It is written as an SBS feed (:func:`rlstm_utils.feeds.sbs.write_sbs`: the project's hex idents of the
flight ids, a position and a velocity message per report, the recording's ground speed, track and vertical
rate; ``--positions-only``: no velocity messages) and replayed once per detector
(:func:`rlstm_utils.encounters.operating.record`) with manned en-route minima, 5 NM and 1,000 ft
(a loss of separation is h < 9,260 m *and* v < 304.8 m: two aircraft on adjacent flight levels, 1,000 ft
apart, are separated). The truth is the recording itself (:func:`rlstm_utils.encounters.recorded.truth`:
every flight on a 5 s grid, never across a silence of more than 30 s, all pairs compared). Alerts are
classified as the encounter benchmark classifies them (correct, short, late, missed for a loss; incorrect
outside 3x the minima, valid inside) at 15, 25 and 60 s of required warning.

Candidate pairs: ``follow`` finds them with a k-d tree on each track's predicted movement over the
look-ahead plus its error radius plus half the horizontal minimum (``conflicts.candidate_pairs``); the
grid (``--grid-m``) only names the sub-airspace of an alert, so no grid size can make a pair go missing.
Here 20 km (about twice the minimum).

    python benchmarks/switzerland_replay.py [--out reports/results/switzerland] [--positions-only]
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import pandas as pd

from rlstm_utils.core import paths
from rlstm_utils.core.provenance import code_version
from rlstm_utils.encounters import alert_classes, operating, recorded
from rlstm_utils.feeds import sbs

MIN_H, MIN_V = 9260.0, 304.8             # 5 NM, 1,000 ft
FOLLOW = dict(min_h_m=MIN_H, min_v_m=MIN_V, lookahead_s=(30.0, 60.0, 90.0, 120.0), grid_m=20000.0,
              origin=(46.81, 8.22))      # the centre of the recording's box (all reports within 200 km)
DETECTORS = (("kf, probability", dict(predictor="kf")), ("imm, probability", dict(predictor="imm")),
             ("kf, bare minima (radius, level 0)", dict(predictor="kf", probe="radius", level=0.0)),
             ("kf, 90 % radius", dict(predictor="kf", probe="radius", level=0.9)))
THRESHOLDS = (0.02, 0.002)               # follow's default; the encounter benchmark's Kalman operating point
T_REQ = (15.0, 25.0, 60.0)


def rows(label, records, truth, hours, **extra) -> list[dict]:
    out = []
    for t_req in T_REQ:
        r = alert_classes.rates(operating.table(records, truth, t_req, min_h=MIN_H, min_v=MIN_V))
        out.append({"detector": label, **extra, "t_req_s": t_req, **r,
                    "incorrect_per_flight_hour": r["incorrect"] / hours, "alerts": sum(x["state"] == "new"
                                                                                       for x in records)})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None,
                    help="default reports/results/switzerland (with --positions-only: its positions_only/)")
    ap.add_argument("--positions-only", action="store_true", help="no velocity messages in the feed")
    args = ap.parse_args()
    out = args.out or paths.PROJECT_ROOT / "reports" / "results" / "switzerland" / (
        "positions_only" if args.positions_only else "")
    version = code_version()
    t_start = time.perf_counter()
    from traffic.data.samples import switzerland

    df = recorded.read(switzerland)
    truth = recorded.truth(df, MIN_H, MIN_V)
    hours = recorded.flight_hours(df)
    print(f"{df.traj_id.nunique()} flights, {len(df)} reports, {hours:.0f} flight hours; {len(truth)} pairs within "
          f"3x the minima, {int(truth.los.sum())} losses of separation", flush=True)
    points, runs = [], []
    with tempfile.TemporaryDirectory() as tmp:
        feed = Path(tmp) / "switzerland.sbs"
        velocity = ["speed_ms", "track_deg", "vrate_ms"] if args.positions_only else []
        lines = sbs.write_sbs(df.drop(columns=velocity), feed)
        for label, kw in DETECTORS:
            t0 = time.perf_counter()
            events, records, summary = operating.record(feed, **FOLLOW, **kw)
            wall = time.perf_counter() - t0
            runs.append({"detector": label, "wall_s": round(wall, 1), "reports": summary["reports"],
                         "skipped": summary["skipped"], "track_events": summary["track_events"],
                         "predictions": summary["predictions"], "probed_pairs": summary["probed_pairs"]})
            if kw.get("probe", "probability") == "probability":
                for p in THRESHOLDS:
                    points += rows(label, operating.replay(events, p), truth, hours, p_alert=p,
                                   p_clear=p / operating.HYSTERESIS)
            else:
                points += rows(label, records, truth, hours, p_alert=None, p_clear=None)
            print(f"  {label}: {wall:.0f} s, skipped {summary['skipped']}", flush=True)
    out.mkdir(parents=True, exist_ok=True)
    table = pd.DataFrame(points)
    table.to_csv(out / "points.csv", index=False)
    truth.drop(columns=["a_hex", "b_hex", "planned", "pattern_a", "pattern_b"]).to_csv(out / "pairs.csv",
                                                                                       index=False)
    manifest = {**version, "sample": "traffic.data.samples.switzerland", "flights": int(df.traj_id.nunique()),
                "reports": int(len(df)), "sbs_lines": lines,
                "velocity_messages": not args.positions_only, "flight_hours": round(hours, 1),
                "pairs_within_3x": int(len(truth)), "losses": int(truth.los.sum()),
                "min_h_m": MIN_H, "min_v_m": MIN_V, "follow": FOLLOW, "thresholds": list(THRESHOLDS),
                "truth": {"grid_s": 5.0, "max_gap_s": 30.0, "k": 3.0}, "runs": runs,
                "wall_s": round(time.perf_counter() - t_start, 1)}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    cols = ["detector", "p_alert", "t_req_s", "losses", *alert_classes.LOSS_CLASSES, "incorrect",
            "incorrect_per_flight_hour", "valid", "warning_s_p50", "alerts"]
    print(table[cols].to_string(index=False))


if __name__ == "__main__":
    main()
