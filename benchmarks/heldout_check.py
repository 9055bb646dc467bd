"""The final check on untouched data: held-out real ADS-B and synthetic geometry cases.

Writes two CSVs in the tidy schema into ``--out``:

* ``heldout_real.csv`` -- raw ADS-B of the ``traffic`` samples that ``adsb-real``
  never reads (:data:`rlstm_utils.data.heldout.HELDOUT_SAMPLES`); uncleaned;
* ``geometry_cases.csv`` -- synthetic antimeridian, pole, turn, climb, hover and
  irregular-interval cases with ``lat_true``/``lon_true``/``alt_true``;

plus ``heldout_summary.csv`` (flights, reports, intervals, speeds per sample).
With ``--evaluate`` it runs ``python -m rlstm_utils evaluate`` on each CSV
(into ``<out>/eval-heldout_real/`` and ``<out>/eval-geometry_cases/``) and
prints the summary tables. These data must never be used for training,
tuning or model selection: run this once, at the end.

    PYTHONPATH=. python benchmarks/heldout_check.py --out /tmp/heldout
    PYTHONPATH=. python benchmarks/heldout_check.py --out /tmp/heldout --evaluate --models cv,kf,imm \\
        --thin-every 1 --checkpoint data/processed/adsb-real [--groups calibration,gliders] [--max-alt-m 1524]

The real samples report every 5 s (calibration, tv_relay) to 10-30 s (gliders,
surveys, calfire), not 1 s: ``--thin-every 2`` doubles that, and evaluate's
cleaning splits trajectories at gaps > 10 s, so most survey, glider and calfire
reports end up in pieces too short to score. ``--thin-every`` applies to the
real data only; the geometry cases (2-3 s) are never thinned.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd

from rlstm_utils.data import heldout

ROOT = Path(__file__).resolve().parents[1]


def write_sets(out: Path, groups=None, max_alt_m=None, max_gs_kt=None, seed: int = 0) -> dict:
    """Write the two CSVs and the per-sample summary; returns {name: path}."""
    out.mkdir(parents=True, exist_ok=True)
    real = heldout.heldout_real(groups, max_alt_m=max_alt_m, max_gs_kt=max_gs_kt)
    geometry = heldout.geometry_cases(seed=seed)
    paths = {"heldout_real": out / "heldout_real.csv", "geometry_cases": out / "geometry_cases.csv"}
    real.to_csv(paths["heldout_real"], index=False)
    geometry.to_csv(paths["geometry_cases"], index=False)
    pd.concat([heldout.summary(real), heldout.summary(geometry.assign(source=geometry.case))]).to_csv(
        out / "heldout_summary.csv", index=False)
    for name, df in (("heldout_real", real), ("geometry_cases", geometry)):
        print(f"{paths[name]}: {df.flight_id.nunique()} flights, {len(df)} reports")
    return paths


def evaluate(csv: Path, out: Path, models=None, thin_every: int = 1, checkpoint=None, extra=()) -> int:
    """``python -m rlstm_utils evaluate`` on ``csv`` into ``out``; prints its summary table."""
    cmd = [sys.executable, "-m", "rlstm_utils", "evaluate", "--data", str(csv), "--out", str(out)]
    if thin_every > 1:
        cmd += ["--thin-every", str(thin_every)]
    if models:
        cmd += ["--models", models]
    if checkpoint:
        cmd += ["--checkpoint", str(checkpoint)]
    cmd += list(extra)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    print("$", " ".join(cmd), flush=True)
    rc = subprocess.run(cmd, env=env).returncode
    if (out / "cleaning_log.csv").exists():
        clog = pd.read_csv(out / "cleaning_log.csv")
        if len(clog):
            print("cleaning log, rows removed per rule:")
            print(clog.groupby("rule", sort=False).rows.agg(["sum", "size"])
                  .rename(columns={"sum": "rows", "size": "trajectories"}).to_string())
    return rc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="folder for the CSVs (and the evaluations)")
    ap.add_argument("--groups", default=None, help=f"comma-separated subset of {','.join(heldout.HELDOUT_SAMPLES)}")
    ap.add_argument("--max-alt-m", type=float, default=None, help="keep real reports below this altitude (m)")
    ap.add_argument("--max-gs-kt", type=float, default=None, help="keep real reports below this ground speed (kt)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the geometry cases")
    ap.add_argument("--evaluate", action="store_true", help="run `python -m rlstm_utils evaluate` on both sets")
    ap.add_argument("--models", default=None, help="passed to evaluate --models (default: evaluate's)")
    ap.add_argument("--thin-every", type=int, default=1, help="evaluate --thin-every for the real data")
    ap.add_argument("--checkpoint", type=Path, default=None, help="passed to evaluate --checkpoint")
    args, extra = ap.parse_known_args(argv)
    groups = [g.strip() for g in args.groups.split(",") if g.strip()] if args.groups else None
    paths = write_sets(args.out, groups, args.max_alt_m, args.max_gs_kt, args.seed)
    if not args.evaluate:
        return 0
    rc = 0
    for name, csv in paths.items():
        thin = args.thin_every if name == "heldout_real" else 1
        rc = max(rc, evaluate(csv, args.out / f"eval-{name}", args.models, thin, args.checkpoint, extra))
    return rc


if __name__ == "__main__":
    sys.exit(main())
