"""Command line: ``python -m rlstm_utils {report,evaluate,simulate}``."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from . import paths


def _report(args):
    from . import report

    try:
        params = {"normalisation": args.normalisation} if args.normalisation != "train" else None
        report.run(profile=args.profile, datasets=args.dataset, out=args.out, data_root=args.data_root,
                   jobs=args.jobs, source=args.notebooks, params=params)
    except report.ReportError as exc:
        print(f"report FAILED: {exc}", file=sys.stderr)
        return 1
    return 0


def _index(args):
    """Re-render index.html from an existing report's manifest (e.g. after adding a variant)."""
    from . import index

    manifest = json.loads((args.out / "manifest.json").read_text())
    (args.out / "index.html").write_text(index.render(args.out, manifest))
    print(f"report: {args.out / 'index.html'}")
    return 0


def _dataset(args):
    """Internal: run one dataset's notebooks (a child of ``report``)."""
    from . import report

    result = Path(args.result)
    try:
        info = report.run_dataset(args.dataset, args.profile, Path(args.out), args.data_root,
                                  params=json.loads(args.params) if args.params else None,
                                  source=args.notebooks)
    except report.ReportError as exc:
        result.write_text(json.dumps({"error": str(exc)}))
        return 1
    result.write_text(json.dumps(info))
    return 0


def _simulate(args):
    from . import simulate

    df = simulate.simulate(n_trajectories=args.n_trajectories, seed=args.seed)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    df.to_csv(args.out, index=False)
    print(f"wrote {len(df):,} reports of {df.traj_id.nunique()} trajectories to {args.out}")
    return 0


def _evaluate(args):
    from . import user_data
    from .schema import DataError

    columns = dict(kv.split("=", 1) for kv in args.column) if args.column else None
    try:
        summary = user_data.evaluate_file(
            args.data, args.out, columns=columns, time_unit=args.time_unit, alt_unit=args.alt_unit,
            models=args.models.split(",") if args.models else None,
            checkpoint=args.checkpoint, online_iters=args.online_iters, repeats=args.repeats,
            thin_every=args.thin_every)
    except (DataError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(summary.to_string(index=False))
    print(f"wrote {Path(args.out) / 'predictions.csv'} and {Path(args.out) / 'summary.csv'}")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m rlstm_utils", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)

    r = sub.add_parser("report", help="run notebooks 01-05 for each dataset and write reports/index.html")
    r.add_argument("--profile", default="paper", choices=["paper", "quick"])
    r.add_argument("--dataset", nargs="+", default=list(paths.DATASETS), choices=list(paths.DATASETS))
    r.add_argument("--out", type=Path, default=paths.REPORTS, help="report folder (default reports/)")
    r.add_argument("--data-root", type=Path, default=None, help="data folder (default data/)")
    r.add_argument("--jobs", type=int, default=2, help="datasets run in parallel (default 2)")
    r.add_argument("--normalisation", default="train", choices=["train", "history"],
                   help="Z-scores from the training set (default) or from each trajectory's past")
    r.add_argument("--notebooks", type=Path, default=None, help=argparse.SUPPRESS)
    r.set_defaults(fn=_report)

    i = sub.add_parser("index", help="re-render reports/index.html from its manifest")
    i.add_argument("--out", type=Path, default=paths.REPORTS)
    i.set_defaults(fn=_index)

    d = sub.add_parser("_dataset", help=argparse.SUPPRESS)
    for a in ("--dataset", "--profile", "--out", "--result", "--data-root", "--params", "--notebooks"):
        d.add_argument(a, default=None)
    d.set_defaults(fn=_dataset)

    s = sub.add_parser("simulate", help="write a uav-sim corpus as CSV")
    s.add_argument("--out", required=True)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--n-trajectories", type=int, default=74)
    s.set_defaults(fn=_simulate)

    e = sub.add_parser("evaluate", help="run every predictor on your own ADS-B CSV")
    e.add_argument("--data", required=True, help="CSV with columns traj_id/flight_id, t, lat, lon, alt")
    e.add_argument("--out", required=True, help="folder for predictions.csv, summary.csv, cleaning_log.csv")
    e.add_argument("--column", action="append", metavar="FILE_NAME=SCHEMA_NAME",
                   help="rename a column, e.g. --column latitude=lat (repeatable)")
    e.add_argument("--time-unit", default="s", choices=["s", "ms", "datetime"])
    e.add_argument("--alt-unit", default="m", choices=["m", "ft"])
    e.add_argument("--models", default=None, help="comma-separated subset of rlstm,lstm,bilstm,rnn,mlp,kf,cv,ca")
    e.add_argument("--checkpoint", type=Path, default=None,
                   help="folder with scaler.json and models/ (default: the last adsb-real run, "
                        "data/history/processed/adsb-real if it exists, else data/processed/adsb-real)")
    e.add_argument("--online-iters", type=int, default=300, help="RLSTM iterations per point (paper: 300)")
    e.add_argument("--repeats", type=int, default=0, help="pretrained copies to use (0: all)")
    e.add_argument("--thin-every", type=int, default=1, help="keep every n-th report (2 for 1 s data)")
    e.set_defaults(fn=_evaluate)

    args = p.parse_args(argv)
    return args.fn(args)


if __name__ == "__main__":
    sys.exit(main())
