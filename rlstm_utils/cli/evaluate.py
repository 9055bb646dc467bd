"""``evaluate``: run every predictor on your own ADS-B CSV."""
from __future__ import annotations

from pathlib import Path

from ..core.config import EvalConfig
from ..core.errors import ConfigError
from ..data import sources
from ..predictors import registry


def add_parser(sub):
    e = sub.add_parser("evaluate", help=__doc__.split(": ", 1)[1])
    e.add_argument("--data", required=True, type=Path,
                   help="CSV with columns traj_id/flight_id, t, lat, lon, alt; or a folder or a glob "
                        "('archive/*.parquet') of CSV/Parquet files, evaluated in partitions of whole flights")
    e.add_argument("--out", required=True, type=Path,
                   help="folder for predictions.csv, summary.csv, cleaning_log.csv")
    add_settings(e)
    return e


def add_settings(e) -> None:
    """The options after ``--data`` and ``--out``: what runs and where (``sweep`` takes them too)."""
    e.add_argument("--column", action="append", default=[], metavar="FILE_NAME=SCHEMA_NAME",
                   help="rename a column, e.g. --column latitude=lat (repeatable)")
    e.add_argument("--time-unit", default="s", choices=list(sources.TIME_UNITS))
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
    e.add_argument("--scheduler", default=None, metavar="local|tcp://HOST:PORT",
                   help="run the partitions on Dask: local (a LocalCluster here) or a running scheduler's "
                        "address; default: in this process (docs/scale.md)")
    e.add_argument("--partition-flights", type=int, default=None, metavar="N",
                   help="whole flights per partition (one task each; default 50); writes predictions/part-*.parquet")
    e.add_argument("--workers", type=int, default=None, help="worker processes of --scheduler local (default 2)")
    e.add_argument("--overwrite", action="store_true",
                   help="replace the results of an earlier run in --out (otherwise refused)")


def parse_models(text: str | None) -> tuple:
    if text is None:
        return ()
    names = tuple(m.strip() for m in text.split(",") if m.strip())
    if not names:
        raise ConfigError(f"--models is empty; choose from {','.join(registry.names())}")
    for n in names:
        registry.get(n)
    return names


def config(args) -> EvalConfig:
    """The :class:`EvalConfig` of the parsed options."""
    return EvalConfig(columns=sources.parse_column_mapping(args.column), time_unit=args.time_unit,
                      alt_unit=args.alt_unit, models=parse_models(args.models), checkpoint=args.checkpoint,
                      online_iters=args.online_iters, repeats=args.repeats, thin_every=args.thin_every,
                      formulation=args.formulation)


def run(args) -> int:
    from ..studies import user_data

    cfg = config(args)
    if scale_requested(args):
        from .. import scale
        from ..scale import cost

        summary, record = scale.evaluate_partitioned(args.data, args.out, cfg, overwrite=args.overwrite,
                                                     scheduler=args.scheduler, workers=args.workers,
                                                     partition_flights=args.partition_flights)
        print(summary.to_string(index=False))
        print("\n".join(cost.lines(record["scale"]["cost"], record["scale"]["estimate"])))
        print(f"wrote {args.out / 'predictions'}/part-*.parquet, {args.out / 'summary.csv'} and "
              f"{args.out / 'run.json'}")
        return 0
    summary = user_data.evaluate_file(args.data, args.out, cfg, overwrite=args.overwrite)
    print(summary.to_string(index=False))
    print(f"wrote {args.out / 'predictions.csv'}, {args.out / 'summary.csv'} and {args.out / 'run.json'}")
    return 0


def scale_requested(args) -> bool:
    """The partitioned path (rlstm_utils.scale): --scheduler, --partition-flights, or a folder/glob."""
    if args.workers is not None and args.scheduler is None:
        raise ConfigError("--workers sizes a --scheduler local cluster; add --scheduler local")
    from ..scale import wants_scale

    return wants_scale(args.data, args.scheduler, args.partition_flights)
