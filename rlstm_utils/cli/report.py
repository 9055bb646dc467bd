"""``report``: run notebooks 01-05 for each dataset and write reports/index.html."""
from __future__ import annotations

import argparse
from pathlib import Path

from .. import paths


def add_parser(sub) -> argparse.ArgumentParser:
    r = sub.add_parser("report", help=__doc__.split(": ", 1)[1])
    r.add_argument("--profile", default="paper", choices=["paper", "quick"])
    r.add_argument("--dataset", nargs="+", default=list(paths.DATASETS), choices=list(paths.DATASETS))
    r.add_argument("--out", type=Path, default=paths.REPORTS, help="report folder (default reports/)")
    r.add_argument("--data-root", type=Path, default=None, help="data folder (default data/)")
    r.add_argument("--jobs", type=int, default=2, help="datasets run in parallel (default 2)")
    r.add_argument("--normalisation", default="train", choices=["train", "history"],
                   help="Z-scores from the training set (default) or from each trajectory's past")
    r.add_argument("--notebooks", type=Path, default=None, help=argparse.SUPPRESS)
    return r


def run(args) -> int:
    from .. import report

    params = {"normalisation": args.normalisation} if args.normalisation != "train" else None
    report.run(profile=args.profile, datasets=args.dataset, out=args.out, data_root=args.data_root,
               jobs=args.jobs, source=args.notebooks, params=params)
    return 0
