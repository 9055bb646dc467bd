"""``sweep``: evaluate for a grid of settings on one scheduler, into one tidy results table."""
from __future__ import annotations

import json
from pathlib import Path

from ..core.errors import ConfigError
from . import evaluate

INTS = ("online_iters", "thin_every", "repeats")


def add_parser(sub):
    p = sub.add_parser("sweep", help=__doc__.split(": ", 1)[1])
    p.add_argument("--data", required=True, type=Path,
                   help="as evaluate's: a CSV/Parquet file, a folder or a glob of them")
    p.add_argument("--out", required=True, type=Path,
                   help="folder for sweep_summary.csv, predictions/setting-SSS/part-*.parquet, cleaning_log.csv")
    p.add_argument("--set", action="append", default=[], dest="grid", metavar="NAME=V1,V2,...",
                   help="a swept setting and its values, e.g. --set online_iters=50,100 (repeatable: the grid is "
                        "every combination); NAME: models (names joined by +: cv+kf,cv+kf+imm), checkpoint "
                        "(none: without), online_iters, repeats (all: every copy), thin_every, formulation")
    evaluate.add_settings(p)
    return p


def _parse(name: str, text: str):
    text = text.strip()
    if name == "models":
        return tuple(n.strip() for n in text.split("+"))
    if name == "checkpoint":
        return None if text.lower() == "none" else Path(text)
    if name == "repeats" and text.lower() == "all":
        return None
    if name in INTS:
        try:
            return int(text)
        except ValueError:
            raise ConfigError(f"--set {name}: {text!r} is not an integer") from None
    return text


def parse_grid(items: list[str]) -> dict:
    """``--set NAME=V1,V2`` options as the grid :func:`rlstm_utils.scale.sweep.sweep` takes."""
    if not items:
        raise ConfigError("sweep needs at least one --set NAME=V1,V2,... (e.g. --set online_iters=50,100)")
    grid = {}
    for item in items:
        name, sep, values = item.partition("=")
        name = name.strip().replace("-", "_")
        if not sep or not name or not values.strip():
            raise ConfigError(f"--set {item!r}: give NAME=V1,V2,... such as online_iters=50,100")
        if name in grid:
            raise ConfigError(f"--set {name} is given twice; list all its values in one --set")
        grid[name] = [_parse(name, v) for v in values.split(",")]
    return grid


def run(args) -> int:
    from ..scale import sweep

    grid = parse_grid(args.grid)
    summary = sweep.sweep(args.data, grid, evaluate.config(args), out=args.out, scheduler=args.scheduler,
                          workers=args.workers, partition_flights=args.partition_flights, overwrite=args.overwrite)
    print(summary.to_string(index=False))
    rec = json.loads((args.out / "run.json").read_text())
    c = rec["scale"]["cost"]
    print(f"{len(rec['settings'])} settings x {rec['scale']['partitions']} partitions = {rec['scale']['tasks']} tasks "
          f"on {c['workers']} worker(s) in {c['wall_s']:.1f} s ({c['task_s']:.1f} worker-s, "
          f"{c['model_iterations']:,} model-iterations)")
    print(f"wrote {args.out / 'predictions'}/setting-*/part-*.parquet, {args.out / 'sweep_summary.csv'} and "
          f"{args.out / 'run.json'}")
    return 0
