"""``evaluate``: run every predictor on your own ADS-B CSV."""
from __future__ import annotations

from pathlib import Path

from ..config import EvalConfig
from ..errors import ConfigError
from ..predictors import registry


def add_parser(sub):
    e = sub.add_parser("evaluate", help=__doc__.split(": ", 1)[1])
    e.add_argument("--data", required=True, type=Path, help="CSV with columns traj_id/flight_id, t, lat, lon, alt")
    e.add_argument("--out", required=True, type=Path,
                   help="folder for predictions.csv, summary.csv, cleaning_log.csv")
    e.add_argument("--column", action="append", default=[], metavar="FILE_NAME=SCHEMA_NAME",
                   help="rename a column, e.g. --column latitude=lat (repeatable)")
    e.add_argument("--time-unit", default="s", choices=["s", "ms", "datetime"])
    e.add_argument("--alt-unit", default="m", choices=["m", "ft"])
    e.add_argument("--models", default=None, help=f"comma-separated subset of {','.join(registry.names())}")
    e.add_argument("--checkpoint", type=Path, default=None,
                   help="a paper checkpoint (data/processed/<dataset>, made by `make report`): adds the paper's "
                        "networks; default: this project's learned predictor and the motion models only")
    e.add_argument("--formulation", default="next", choices=["next", "at"],
                   help="next: predict the next reports, times unknown (the paper's); at: positions at the "
                        "given times of those reports")
    e.add_argument("--online-iters", type=int, default=300, help="RLSTM iterations per point (paper: 300)")
    e.add_argument("--repeats", type=int, default=None, help="pretrained copies to use (default: all)")
    e.add_argument("--thin-every", type=int, default=1, help="keep every n-th report (2 for 1 s data)")
    e.add_argument("--overwrite", action="store_true",
                   help="replace the results of an earlier run in --out (otherwise refused)")
    return e


def parse_models(text: str | None) -> tuple:
    if text is None:
        return ()
    names = tuple(m.strip() for m in text.split(",") if m.strip())
    if not names:
        raise ConfigError(f"--models is empty; choose from {','.join(registry.names())}")
    for n in names:
        registry.get(n)
    return names


def run(args) -> int:
    from .. import sources, user_data

    cfg = EvalConfig(columns=sources.parse_column_mapping(args.column), time_unit=args.time_unit,
                     alt_unit=args.alt_unit, models=parse_models(args.models), checkpoint=args.checkpoint,
                     online_iters=args.online_iters, repeats=args.repeats, thin_every=args.thin_every,
                     formulation=args.formulation)
    summary = user_data.evaluate_file(args.data, args.out, cfg, overwrite=args.overwrite)
    print(summary.to_string(index=False))
    print(f"wrote {args.out / 'predictions.csv'}, {args.out / 'summary.csv'} and {args.out / 'run.json'}")
    return 0
