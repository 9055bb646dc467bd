"""``evaluate``: run every predictor on your own ADS-B CSV.

With ``--horizons`` it also scores the predictors that can predict at given times (``mix``, ``lookahead``
when asked for with ``--models``, and the motion models) at those look-aheads
(:mod:`rlstm_utils.studies.horizons`). Their error radii are calibrated here, on the simulated flights
``follow`` calibrates on (:func:`.surveillance.conflicts.calibrate`): the surveillance layer sits above
``studies``, so the command line joins the two.
"""
from __future__ import annotations

import logging
from pathlib import Path

from ..core import validate
from ..core.config import EvalConfig
from ..core.errors import ConfigError
from ..data import sources
from ..predictors import registry

log = logging.getLogger(__name__)
AT_MODELS = ("mix", "lookahead", *registry.names(family="motion"))   # what --horizons scores: positions at times


def add_parser(sub):
    e = sub.add_parser("evaluate", help=__doc__.split(": ", 1)[1])
    e.add_argument("--data", required=True, type=Path,
                   help="CSV with columns traj_id/flight_id, t, lat, lon, alt; or a folder or a glob "
                        "('archive/*.parquet') of CSV/Parquet files, evaluated in partitions of whole flights")
    e.add_argument("--out", required=True, type=Path,
                   help="folder for predictions.csv, summary.csv, cleaning_log.csv")
    e.add_argument("--horizons", default=None, metavar="SECONDS",
                   help=f"also score mix (lookahead with --models) and the motion models at these look-aheads, "
                        f"e.g. 10,30,60,120 (each > 0 and "
                        f"<= {validate.MAX_EVAL_HORIZON_S:g} s): error and coverage of their error radii per "
                        f"look-ahead in horizons.csv (docs/evaluate.md)")
    e.add_argument("--no-predictions", action="store_true",
                   help="write no prediction rows, only summary.csv, cleaning_log.csv and run.json "
                        "(the partitioned path: the rows are never sent back; docs/scale.md)")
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
    seconds = validate.horizons(args.horizons) if args.horizons is not None else None
    if cfg.models and set(cfg.models) <= {"lookahead"} and seconds is None:
        raise ConfigError("--models lookahead needs --horizons: the look-ahead network predicts positions at given "
                          "times, not at the next reports; give e.g. --models lookahead --horizons 10,30,60,120")
    if scale_requested(args):
        if seconds is not None:
            raise ConfigError("--horizons scores one file in this process; it does not combine with --scheduler, "
                              "--partition-flights, --no-predictions or a folder or glob as --data")
        from .. import scale
        from ..scale import cost

        summary, record = scale.evaluate_partitioned(args.data, args.out, cfg, overwrite=args.overwrite,
                                                     scheduler=args.scheduler, workers=args.workers,
                                                     partition_flights=args.partition_flights,
                                                     predictions=not args.no_predictions)
        print(summary.to_string(index=False))
        print("\n".join(cost.lines(record["scale"]["cost"], record["scale"]["estimate"])))
        rows = "" if args.no_predictions else f"{args.out / 'predictions'}/part-*.parquet, "
        print(f"wrote {rows}{args.out / 'summary.csv'} and {args.out / 'run.json'}")
        return 0
    lookahead = None if seconds is None else lookahead_request(cfg, seconds)
    summary = user_data.evaluate_file(args.data, args.out, cfg, overwrite=args.overwrite, lookahead=lookahead)
    if len(summary):
        print(summary.to_string(index=False))
    if lookahead is not None:
        print_horizons(args.out / "horizons.csv")
    written = [args.out / n for n in ("predictions.csv", "summary.csv", "horizons.csv") if (args.out / n).exists()]
    print(f"wrote {', '.join(map(str, written))} and {args.out / 'run.json'}")
    return 0


def lookahead_request(cfg: EvalConfig, seconds: tuple):
    """The :class:`~rlstm_utils.studies.horizons.Request` of ``--horizons``: the wanted predictors that predict at
    given times (``mix`` as ``follow --learned`` runs it; the motion models with evaluate's fitted settings) and
    their error radii at ``seconds``, calibrated on ``follow``'s simulated calibration flights."""
    from ..studies import horizons, user_data

    wanted = list(cfg.models or user_data.default_models(cfg.checkpoint is not None))
    left = [n for n in wanted if n not in AT_MODELS]
    if len(left) == len(wanted):
        raise ConfigError(f"--horizons scores {','.join(AT_MODELS)} (predictors of positions at given times); "
                          f"--models {','.join(wanted)} has none of them")
    if left:
        log.warning("--horizons scores %s only (predictors of positions at given times); not %s",
                    ",".join(AT_MODELS), ",".join(left))

    def build():
        from ..studies import default_model
        from ..surveillance import calibration, conflicts, predict
        from ..surveillance.mixture_adapter import MixtureAdapter

        motion = [n for n in wanted if n in AT_MODELS and n not in ("mix", "lookahead")]
        checkpoint = Path(cfg.checkpoint) if cfg.checkpoint else None
        out = [MixtureAdapter(default_model.load_default_mixture("at"))] if "mix" in wanted else []
        if "lookahead" in wanted:
            from ..encounters import lookahead_training

            out.append(lookahead_training.load_default())
        out += [predict.MotionPredictor(p.model) for p in user_data.build_predictors(checkpoint, motion, cfg, None)]
        flights = calibration.calibration_data()
        radii = {}
        for p in out:
            r = conflicts.calibrate(p, flights, lags=seconds, level=horizons.LEVEL)
            radii[p.name] = (r.horizontal, r.vertical)
            log.info("%s error radii at %.0f%% on %d simulated flights: %s m horizontally, %s m vertically at %s s",
                     p.name, 100 * horizons.LEVEL, flights.traj_id.nunique(), [f"{v:.0f}" for v in r.horizontal],
                     [f"{v:.0f}" for v in r.vertical], list(seconds))
        return out, radii

    return horizons.Request(seconds=tuple(seconds), predictors=build)


def print_horizons(path: Path) -> None:
    """The look-ahead table, the columns a reader compares first."""
    import pandas as pd

    table = pd.read_csv(path)
    cols = ["model", "horizon_s", "n_points", "mean_3d_m", "median_3d_m", "p90_3d_m", "mean_h_m", "mean_v_m",
            "radius_h_m", "coverage_h", "radius_v_m", "coverage_v", "n_gap", "n_past_end"]
    print(table[cols].to_string(index=False, float_format=lambda v: f"{v:.3g}", na_rep=""))


def scale_requested(args) -> bool:
    """The partitioned path (rlstm_utils.scale): --scheduler, --partition-flights, --no-predictions, or a
    folder/glob."""
    if args.workers is not None and args.scheduler is None:
        raise ConfigError("--workers sizes a --scheduler local cluster; add --scheduler local")
    from ..scale import wants_scale

    return getattr(args, "no_predictions", False) or wants_scale(args.data, args.scheduler, args.partition_flights)
