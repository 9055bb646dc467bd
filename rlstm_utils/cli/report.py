"""``report``: run the chapters for each dataset and write reports/index.html."""
from __future__ import annotations

import argparse
from pathlib import Path

from ..core import paths


def add_parser(sub) -> argparse.ArgumentParser:
    r = sub.add_parser("report", help=__doc__.split(": ", 1)[1])
    r.add_argument("--profile", default="paper", choices=["paper", "quick"])
    r.add_argument("--dataset", nargs="+", default=list(paths.DATASETS), choices=list(paths.DATASETS))
    r.add_argument("--out", type=Path, default=paths.REPORTS, help="report folder (default reports/)")
    r.add_argument("--data-root", type=Path, default=None, help="data folder (default data/)")
    r.add_argument("--jobs", type=int, default=2, help="worker processes running notebooks side by side (default 2)")
    r.add_argument("--normalisation", default="train", choices=["train", "history"],
                   help="Z-scores from the training set (default) or from each trajectory's past")
    r.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="a chapter parameter, given to every notebook that declares it (repeatable; "
                        "VALUE is read as JSON, else as text), e.g. --param extra_test=300")
    r.add_argument("--chapters", nargs="+", default=None, metavar="NN",
                   help="run only these chapters, by number or name (e.g. --chapters 01 02 03); default all")
    r.add_argument("--html-only", action="store_true",
                   help="export the HTML of the executed chapters already in --out again (after a change to the "
                        "export), running nothing")
    r.add_argument("--notebooks", type=Path, default=None, help=argparse.SUPPRESS)
    return r


def chapter_names(wanted) -> tuple | None:
    """``["01", "4", "06_beyond"]`` -> the chapters' notebook names, in the report's order."""
    from ..core.errors import ConfigError
    from ..report import chapters

    if not wanted:
        return None
    out = []
    for w in wanted:
        hits = [n for n in chapters.NOTEBOOKS if n == w or n.split("_")[0] == w.zfill(2)]
        if not hits:
            raise ConfigError(f"--chapters {w}: no such chapter; the chapters are {', '.join(chapters.NOTEBOOKS)}")
        out += hits
    return tuple(n for n in chapters.NOTEBOOKS if n in out)


def parse_params(pairs, source: Path | None = None) -> dict:
    """``["extra_test=300", ...]`` -> ``{"extra_test": 300}``; a name no chapter declares is an error
    that lists the ones that exist."""
    import json

    import papermill as pm

    from ..core.errors import ConfigError
    from ..report import chapters

    declared = {}
    for name in chapters.NOTEBOOKS:
        for key, info in pm.inspect_notebook(str(Path(source or paths.NOTEBOOKS) / f"{name}.ipynb")).items():
            declared.setdefault(key, info)
    out = {}
    for pair in pairs:
        name, sep, text = pair.partition("=")
        if not sep or not name:
            raise ConfigError(f"--param {pair!r}: write NAME=VALUE, e.g. --param extra_test=300")
        if name not in declared or name in chapters.RUN_PARAMETERS:
            known = sorted(k for k in declared if k not in chapters.RUN_PARAMETERS)
            raise ConfigError(f"--param {name}: no chapter has this parameter (or it has an option of its own); "
                              f"the chapters' parameters are {', '.join(known)}")
        try:
            out[name] = json.loads(text)
        except json.JSONDecodeError:
            out[name] = text
    return out


def run(args) -> int:
    from ..report import build

    if args.html_only:
        done = build.rerender(args.out)
        print(f"report: exported {len(done)} executed chapters of {args.out} again")
        return 0

    params = {"normalisation": args.normalisation} if args.normalisation != "train" else {}
    params = {**params, **parse_params(args.param, args.notebooks)} or None
    build.run(profile=args.profile, datasets=args.dataset, out=args.out, data_root=args.data_root,
               jobs=args.jobs, source=args.notebooks, params=params, chapters=chapter_names(args.chapters))
    return 0
