"""``index``: re-render reports/index.html from its manifest (e.g. after adding a variant)."""
from __future__ import annotations

import json
from pathlib import Path

from ..core import paths
from ..core.errors import ReportError


def add_parser(sub):
    i = sub.add_parser("index", help=__doc__.split(": ", 1)[1])
    i.add_argument("--out", type=Path, default=paths.REPORTS)
    return i


def run(args) -> int:
    from ..report import index

    path = args.out / "manifest.json"
    if not path.exists():
        raise ReportError(f"no report in {args.out} (missing {path.name}): run `make report` first")
    (args.out / "index.html").write_text(index.render(args.out, json.loads(path.read_text())))
    print(f"report: {args.out / 'index.html'}")
    return 0
