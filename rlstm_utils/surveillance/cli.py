"""Command line: ``follow`` (the data processing centre) and the SBS writer.

``add_parser(subparsers)`` registers ``follow``; ``add_sbs_parser(subparsers)``
registers ``sbs`` (a tidy CSV to SBS text). Each ``run*`` returns an exit status.
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import logging
import signal
import sys
import time
import zoneinfo
from contextlib import ExitStack
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..core import paths, settings, validate
from ..core.errors import ConfigError, FeedError, FeedLost, OutputError
from ..data import simulate, sources
from ..data.schema import DataError
from ..feeds import feed, sbs
from ..predictors import baselines
from . import predict, sink
from .conflicts import CAL_LAGS, AlertConfig, Radius, calibrate
from .service import FEED_LOST, Service, ServiceConfig
from .signals import Signals, Stop
from .tracks import TrackConfig
from .uncertainty import Spread, calibrate_spread

log = logging.getLogger(__name__)

CALIBRATION_SEED, CALIBRATION_TRAJECTORIES = 1000, 40
SPREAD_TRAJECTORIES, SPREAD_LEVEL = 160, 0.9     # the probability probe's calibration flights and level
FOLLOW_DESCRIPTION = (
    "The data processing centre of the paper's Fig. 1: read SBS (BaseStation) messages from a receiver "
    "(--sbs HOST:PORT) or a recorded file (--replay: SBS text or a tidy CSV), keep one cleaned track per "
    "UAV, predict every UAV at each report and raise conflict alerts (JSON lines). Bad lines are counted "
    "by kind and skipped. Exit status: 0 at the end of a replay, after --duration or on SIGTERM; 2 bad data or "
    "settings; 3 motion-model settings; 4 a feed that cannot be reached (or never sends a whole line); 5 an "
    "output that cannot be written; 6 a live feed lost for good (closed or silent, --reconnect used up; the "
    "final status says reason feed_lost); 130 Ctrl-C. See docs/surveillance.md.")


def _floats(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated seconds, not {text!r}") from None
    if not values or not all(0 < v <= validate.MAX_HORIZON_S for v in values):
        raise argparse.ArgumentTypeError(f"horizons must be seconds > 0 and <= {validate.MAX_HORIZON_S:g}, "
                                         f"not {text!r}")
    return values


def _origin(text: str) -> tuple[float, float]:
    try:
        lat, lon = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON in degrees, not {text!r}") from None
    if not (abs(lat) <= 90 and abs(lon) <= 180):
        raise argparse.ArgumentTypeError(f"LAT must be in [-90, 90] and LON in [-180, 180], not {text!r}")
    return lat, lon


def _zone(text: str) -> str:
    try:
        sbs.Zone(text)
    except (ValueError, zoneinfo.ZoneInfoNotFoundError):
        raise argparse.ArgumentTypeError(f"expected a time zone such as UTC or Europe/Paris, not {text!r}") from None
    return text


def parser() -> argparse.ArgumentParser:
    """The ``follow`` command's parser alone (``parser().parse_args(["follow", ...])``), for callers below the
    command line such as :func:`rlstm_utils.encounters.scenario_study.follow`."""
    p = argparse.ArgumentParser(prog="python -m rlstm_utils")
    add_parser(p.add_subparsers(dest="cmd", required=True))
    return p


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``follow`` on an ``argparse`` sub-parsers object; returns its parser."""
    f = subparsers.add_parser("follow", help="follow an ADS-B feed (SBS), predict every UAV, raise conflict alerts",
                              description=FOLLOW_DESCRIPTION)
    src = f.add_mutually_exclusive_group(required=True)
    src.add_argument("--sbs", metavar="HOST:PORT", help="SBS-1/BaseStation TCP feed (dump1090/readsb port 30003)")
    src.add_argument("--replay", type=Path, metavar="FILE", help="SBS text file or a CSV in the tidy schema")
    f.add_argument("--time-unit", default="s", choices=sorted(sources.TIME_UNITS),
                   help="unit of a CSV replay's t column (SBS carries its own times)")
    f.add_argument("--sbs-tz", type=_zone, default="UTC", metavar="ZONE",
                   help="time zone of the SBS time stamps (default UTC): dump1090-mutability stamps its receiver's "
                        "local time, e.g. Europe/Paris (reports stamped hours ahead of UTC are dropped as "
                        "future_time)")
    f.add_argument("--speed", type=float, default=None, help="replay N times real time (default: as fast as possible)")
    f.add_argument("--reconnect", type=int, default=0,
                   help="failed attempts in a row before giving up a live feed (exit 6); an attempt fails unless its "
                        "connection delivers at least one whole line (default 0: the first drop ends the run)")
    f.add_argument("--backoff", type=float, default=1.0,
                   help="wait before reconnecting, seconds: doubled per failed attempt in a row, at most 60 s, each "
                        "wait times a random factor in [0.5, 1) (jitter)")
    f.add_argument("--idle-timeout", type=float, default=15.0,
                   help="wall seconds without data after which a connection counts as dead (dropped, and retried "
                        "per --reconnect) and the status says the feed is silent")
    f.add_argument("--duration", type=float, default=None, help="stop after S wall seconds")
    f.add_argument("--alerts", type=Path, default=None,
                   help="append alerts as JSON lines to this file, each line whole and flushed when raised; the file "
                        "is never truncated, and one run at a time may write it (a lock); '-': stdout")
    f.add_argument("--status", type=Path, default=None,
                   help="write the summary JSON here at exit and on SIGHUP ('-': stdout, at exit)")
    f.add_argument("--status-every", type=float, default=10.0, help="seconds between status lines on stderr (0: none)")
    f.add_argument("--tick-grid", action="store_true",
                   help="batches on whole seconds of feed time, probed at their boundary, as the nodes of "
                        "`nodes` batch (docs/scale.md): the single-process reference of a multi-node deployment")
    f.add_argument("--flush-after", type=flush_after, default=1.0, metavar="S",
                   help="with --tick-grid, " + FLUSH_HELP)
    add_service_options(f)
    f.set_defaults(fn=run)
    return f


FLUSH_HELP = ("live (--sbs): wall seconds an open batch waits past its boundary for a report to close it before "
              "it is published without one (default 1; 'off': it waits for the next report, for ever on a silent "
              "feed)")


def flush_after(text: str) -> float | None:
    """``--flush-after``: seconds (0 or more), or ``off`` (None)."""
    if text.strip().lower() == "off":
        return None
    value = float(text)
    if not value >= 0:
        raise ValueError(text)
    return value


def add_service_options(f) -> None:
    """The options that configure the service itself (plane, probe, predictor), shared by ``follow`` and
    the nodes of a multi-node deployment."""
    f.add_argument("--grid-m", type=float, default=2000.0, help="sub-airspace size g, metres")
    f.add_argument("--origin", type=_origin, default=None, metavar="LAT,LON",
                   help="origin of the local plane and its grid (default: the first report of the first confirmed "
                        "track); a negative latitude needs '=': --origin=-33.9,151.2")
    f.add_argument("--expire", type=float, default=60.0, help="drop a track silent this many feed seconds")
    settings.add_options(f, AlertConfig)         # --min-h, --min-v, --p-alert, --p-clear, --pair-correlation
    f.set_defaults(configs=(AlertConfig,))       # checked from their fields before the command runs
    f.add_argument("--horizons", type=_floats, default=predict.LOOKAHEAD_S,
                   help="look-ahead seconds after the next two reports (default 10,20,30)")
    f.add_argument("--predictor", default="kf", choices=sorted(baselines.PHYSICS),
                   help="motion model (default kf: chosen on validation encounters, docs/surveillance.md)")
    f.add_argument("--motion-params", type=Path, default=None,
                   help="fitted motion-model settings (baselines.save JSON, e.g. a run's physics.json)")
    f.add_argument("--level", type=float, default=0.0,
                   help="with --probe radius: conformal level of the error radius added to the minima for both UAVs "
                        "(default 0: the bare minima on the predicted paths; 0.9 alerts every pair within ~1.2 km)")
    f.add_argument("--probe", default="probability", choices=("radius", "probability"),
                   help="probability (default): alert on the probability of losing the minima, from each track's own "
                        "spread; radius: alert when the minima inflated by both error radii (--level) are infringed")
    f.add_argument("--calibration", type=Path, default=None,
                   help="error radii JSON: read if it exists, else calibrated on uav-sim data and written")


def _motion(args) -> predict.MotionPredictor:
    if args.motion_params is not None:
        return predict.MotionPredictor(baselines.load(args.motion_params, [args.predictor])[args.predictor])
    return predict.motion(args.predictor)


@lru_cache(maxsize=4)
def _calibration_flights(n_trajectories: int, seed: int):
    return simulate.simulate(n_trajectories, seed=seed)


def calibration_data(n_trajectories: int = CALIBRATION_TRAJECTORIES, seed: int = CALIBRATION_SEED):
    """The uav-sim flights the error radii are calibrated on (``simulate(n_trajectories, seed)``),
    simulated once per process: a copy, so a caller cannot change the next one's."""
    return _calibration_flights(n_trajectories, seed).copy()


def learned_calibration(path: Path | None, name: str) -> Path | None:
    """Where the radii of the learned predictor ``name`` are cached beside the motion model's ``path``."""
    return None if path is None else path.with_name(f"{path.stem}_{name}{path.suffix}")


RADII_KEYS = tuple(f.name for f in dataclasses.fields(Radius))      # what Radius.to_dict writes


def _read_radii(path: Path) -> dict:
    """A saved error-radii file; anything else is a DataError naming the file (and the line of a JSON
    error), so that a mistyped --calibration path is neither a traceback nor overwritten."""
    hint = "delete it to recalibrate, or give --calibration another file"
    try:
        saved = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DataError(f"not an error-radii file: {exc.msg} at column {exc.colno}; {hint}", file=path,
                        line=exc.lineno) from None
    except (UnicodeDecodeError, OSError) as exc:
        raise DataError(f"cannot read the error-radii file ({exc}); {hint}", file=path) from None
    if not isinstance(saved, dict) or not all(k in saved for k in RADII_KEYS):
        raise DataError(f"not an error-radii file (a JSON object with {', '.join(RADII_KEYS)}); {hint}", file=path)
    problem = _radii_problem(saved)
    if problem:
        raise DataError(f"not a usable error-radii file: {problem}; {hint}", file=path)
    return saved


def _numbers(v) -> bool:
    return isinstance(v, list) and bool(v) and all(map(validate.finite_number, v))


def _radii_problem(saved: dict) -> str:
    """What makes saved radii unusable ('' if nothing): radii that are not finite and >= 0, or do not
    match the lags, would silence or break every alert."""
    lags = saved["lags"]
    if not _numbers(lags) or min(lags) <= 0 or any(b <= a for a, b in zip(lags, lags[1:])):
        return "'lags' must be a list of increasing positive seconds"
    for key in ("horizontal", "vertical"):
        r = saved[key]
        if not _numbers(r) or min(r) < 0:
            return f"'{key}' must be a list of finite radii >= 0 (metres)"
        if len(r) != len(lags):
            return f"'{key}' has {len(r)} radii for {len(lags)} lags"
    level = saved["level"]
    if not validate.finite_number(level) or not 0 <= level < 1:
        return f"'level' must be a number in [0, 1), not {level!r}"
    return ""


def radius_for(predictor, level: float, path: Path | None = None, seed: int = CALIBRATION_SEED,
               n_trajectories: int = CALIBRATION_TRAJECTORIES) -> Radius:
    """The error radius of ``predictor`` at ``level``: read from ``path`` if it holds one calibrated
    for this predictor (its name and :func:`.predict.describe`: settings, weights), level and
    calibration flights, else calibrated on ``simulate(n_trajectories, seed)`` (and written there)."""
    if level <= 0:
        return Radius.zero()
    key = {"predictor": predict.describe(predictor), "level": float(level), "seed": int(seed),
           "trajectories": int(n_trajectories)}
    if path is not None and path.exists():
        saved = _read_radii(path)
        if saved.get("calibrated_for") == key:
            return Radius.from_dict(saved)
        if "calibrated_for" not in saved:
            log.warning("%s does not record what its radii were calibrated for (an older file): recalibrating "
                        "%s at %s", path, predictor.name, level)
        else:
            log.warning("%s holds radii calibrated for another predictor, level or calibration set (%s, level "
                        "%s): recalibrating %s at %s", path, saved.get("predictor"), saved.get("level"),
                        predictor.name, level)
    t0 = time.perf_counter()
    radius = calibrate(predictor, calibration_data(n_trajectories, seed), level=level)
    log.info("calibrated %s error radii at %.0f%% on uav-sim seed %d in %.1f s: %s m at %s s", predictor.name,
             100 * level, seed, time.perf_counter() - t0, [round(r) for r in radius.horizontal], radius.lags)
    if path is not None:                      # written whole or not at all: a cut-off file would be refused
        _write_calibration(path, {**radius.to_dict(), "calibrated_for": key})
    return radius


def _write_calibration(path: Path, record: dict) -> None:
    try:
        paths.write_atomic(path, lambda tmp: tmp.write_text(json.dumps(record, indent=1)))
    except OSError as exc:
        raise OutputError(f"--calibration {path}: cannot be written ({exc.strerror or exc})") from None


def spread_for(predictor, path: Path | None = None, seed: int = CALIBRATION_SEED,
               n_trajectories: int = SPREAD_TRAJECTORIES, lags=CAL_LAGS) -> Spread:
    """The probability probe's calibration of ``predictor`` (:func:`.uncertainty.calibrate_spread` on
    ``simulate(n_trajectories, seed)``) at ``lags`` seconds (the probe's: up to 40 s; held beyond the last):
    read from ``path`` when it holds one made for this predictor, these flights and lags, else calibrated (and
    written there). Without ``path``, the user's cache (:func:`.paths.cache_dir`) holds it, named by a digest
    of what it was calibrated for: the first ``follow`` calibrates (5-25 s), later ones start at once. A predictor
    that carries its own calibrated ``spread`` (the look-ahead network,
    :mod:`rlstm_utils.encounters.lookahead_spread`) gives that."""
    own = getattr(predictor, "spread", None)
    if isinstance(own, Spread):
        return own
    key = {"predictor": predict.describe(predictor), "level": SPREAD_LEVEL, "seed": int(seed),
           "trajectories": int(n_trajectories)}
    lags = tuple(float(v) for v in lags)
    if lags != CAL_LAGS:                        # the probe's lags go unnamed (files made before lags were a choice)
        key["lags"] = list(lags)
    cached = path is None
    if cached:
        digest = hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:16]
        path = paths.cache_dir() / "calibration" / f"spread_{predictor.name}_{digest}.json"
    if path.exists():
        try:
            saved = _read_radii(path)                 # a spread is a Radius of factors: the same file form
        except (ConfigError, DataError) as exc:
            if not cached:
                raise
            log.warning("ignoring a broken calibration cache %s (%s)", path, exc)
            saved = {}
        if saved.get("calibrated_for") == key:
            return Spread.from_dict(saved)
    t0 = time.perf_counter()
    spread = calibrate_spread(predictor, calibration_data(n_trajectories, seed), lags, SPREAD_LEVEL)
    log.info("calibrated %s's spread on uav-sim seed %d in %.1f s: factors %s at %s s", predictor.name, seed,
             time.perf_counter() - t0, [round(c, 1) for c in spread.horizontal], spread.lags)
    try:
        if cached:
            path.parent.mkdir(parents=True, exist_ok=True)
        _write_calibration(path, {**spread.to_dict(), "calibrated_for": key})
    except (OSError, OutputError) as exc:
        if not cached:
            raise
        log.warning("the calibration cache %s cannot be written (%s): the next run calibrates again", path, exc)
    return spread


def spread_file(path: Path | None, name: str) -> Path | None:
    """Where ``name``'s spread is cached beside the error-radii file ``path``."""
    return learned_calibration(path, f"spread_{name}")


def build_service(args, alerts_out=None, learned=None) -> Service:
    """A :class:`Service` configured from ``follow``'s arguments; ``learned`` (a predictor with
    ``kind == "learned"``, e.g. :class:`.predict.LearnedAdapter`) gets its own error radii."""
    config = ServiceConfig(tracks=TrackConfig(grid_m=args.grid_m, expire_s=args.expire),
                           alerts=settings.from_args(AlertConfig, args),
                           lookahead_s=tuple(args.horizons), status_every_s=args.status_every,
                           live=args.sbs is not None, silent_after_s=args.idle_timeout, probe=args.probe,
                           sbs_zone=None if args.sbs_tz == "UTC" else args.sbs_tz,
                           tick_grid=bool(getattr(args, "tick_grid", False)), tick_s=float(getattr(args, "tick", 1.0)),
                           flush_after_s=getattr(args, "flush_after", 1.0))
    motion = _motion(args)
    predictors = [motion] if learned is None else [motion, learned]
    radius, spread = {}, {}
    if args.probe == "probability":
        if args.level > 0:
            log.warning("--level %g is the radius probe's: the probability probe uses each track's own spread "
                        "(give --probe radius to inflate the minima)", args.level)
        for p in predictors:
            spread[p.name] = spread_for(p, spread_file(args.calibration, p.name))
    else:
        radius[motion.name] = radius_for(motion, args.level, args.calibration)
        if learned is not None:       # its own radii, cached beside the motion model's
            radius[learned.name] = radius_for(learned, args.level, learned_calibration(args.calibration, learned.name))
    return Service(config, motion=motion, learned=learned, radius=radius, alerts_out=alerts_out, origin=args.origin,
                   spread=spread)


def run(args, learned=None) -> int:
    """``follow``: 0 at the end of a replay, after ``--duration`` or on SIGTERM, 130 on Ctrl-C (open alerts
    closed as ``stopped`` and the status written either way); a live feed lost for good is FeedLost (exit 6:
    open alerts closed as ``feed_lost``, the status written first, its ``reason`` ``feed_lost``); a missing
    replay file is a DataError (exit 2), a feed that cannot be reached a FeedError (exit 4), an output that
    cannot be written an OutputError (exit 5). The alerts file is opened only once everything that can fail
    at start has succeeded."""
    address = feed.parse_hostport(args.sbs) if args.sbs is not None else None   # a bad port: before any work
    if args.replay is not None and not args.replay.exists():
        raise DataError("replay file not found", file=args.replay)
    if args.status is not None and str(args.status) != "-":
        sink.check_writable(sink.status_target(args.status), "--status")   # now, not at exit
    service = build_service(args, None, learned)      # calibration, motion-model settings: may fail
    deadline = None if args.duration is None else time.monotonic() + args.duration
    if args.replay is not None:
        messages = feed.replay(args.replay, args.speed, service.skipped, time_unit=args.time_unit, deadline=deadline,
                               zone=service.config.sbs_zone)
    else:
        host, port = address
        messages = feed.tcp_lines(host, port, reconnect=args.reconnect, backoff=args.backoff, deadline=deadline,
                                  events=service.stats, idle_timeout=args.idle_timeout, counts=service.skipped)
    code, lost = 0, None
    with ExitStack() as stack:
        if args.alerts is not None:
            service.alerts.out = sink.StreamSink(sys.stdout) if str(args.alerts) == "-" else sink.AlertFile(args.alerts)
            stack.callback(service.alerts.out.close)

        def rotate():
            log.info("SIGHUP: reopening %s and rewriting the status", args.alerts)
            if service.alerts.out is not None:
                service.alerts.out.reopen()
            _write_status(args.status, service.summary(), at_exit=False)

        signals = stack.enter_context(Signals(on_hup=rotate))
        try:
            summary = service.run(messages, duration=args.duration, guard=signals.critical)
            if deadline is not None and time.monotonic() >= deadline:     # the feed's own end was --duration
                summary["reason"] = service.reason = "duration"
        except FeedLost as exc:
            log.error("%s: stopping", exc)
            lost, summary = exc, service.stop(FEED_LOST)
        except ConnectionError as exc:
            raise FeedError(f"feed {args.sbs}: {exc}") from None
        except Stop as stop:
            log.info("%s: stopping", signal.Signals(stop.signum).name)
            summary = service.stop(why="interrupted" if stop.signum == signal.SIGINT else None)
            code = 130 if stop.signum == signal.SIGINT else 0
    _write_status(args.status, summary)
    if lost is not None:
        raise FeedLost(f"{lost}; open alerts closed with reason {FEED_LOST}") from None
    if code == 130:
        print("interrupted", file=sys.stderr)
    return code


def _write_status(path: Path | None, summary: dict, at_exit: bool = True) -> None:
    if path is None or (str(path) == "-" and not at_exit):
        return
    text = json.dumps(summary, indent=1, default=str)
    if str(path) == "-":
        try:
            sys.stdout.write(text + "\n")
            sys.stdout.flush()
        except OSError as exc:                        # a reader that went away (EPIPE): one line, not a traceback
            sink.quiet_stdout(exc)
            raise OutputError(f"--status -: cannot be written ({exc.strerror or exc})") from None
        return
    target = sink.status_target(path)
    try:
        paths.write_atomic(target, lambda tmp: tmp.write_text(text))
    except OSError as exc:
        raise OutputError(f"--status {path}: cannot be written ({exc.strerror or exc})") from None


def add_sbs_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``sbs``: a tidy trajectory CSV to SBS text."""
    s = subparsers.add_parser("sbs", help="write a tidy trajectory CSV as SBS-1/BaseStation text")
    s.add_argument("--data", required=True, type=Path, help="CSV with traj_id, flight_id, t, lat, lon, alt")
    s.add_argument("--out", required=True, type=Path, help="SBS text file to write")
    s.set_defaults(fn=run_sbs)
    return s


def run_sbs(args) -> int:
    try:
        df = sources.read_csv(args.data)
    except DataError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    df = _writable_reports(df, args.data)
    n = sbs.write_sbs(df, args.out)
    print(f"wrote {n:,} SBS lines for {df.traj_id.nunique()} trajectories to {args.out}")
    return 0


def _writable_reports(df, path):
    """The rows SBS can carry (a time, and a position on the globe); the others are left out and
    counted on stderr, with the first one named."""
    t, lat, lon, alt = (df[c].to_numpy(float) for c in ("t", "lat", "lon", "alt"))
    ok = np.isfinite(t) & np.isfinite(lat) & np.isfinite(lon) & np.isfinite(alt) & (np.abs(lat) <= 90) & \
        (np.abs(lon) <= 180)
    if not ok.all():
        first = df[~ok].iloc[0]
        log.warning("%s: left out %d of %d rows with a missing or non-finite t, lat, lon or alt, or a position "
                    "off the globe (the first: traj_id %s, t %s, lat %s, lon %s, alt %s)", path, int((~ok).sum()),
                    len(df), first.traj_id, first.t, first.lat, first.lon, first.alt)
    return df[ok]


def main(argv=None) -> int:
    """Stand-alone entry point (the package CLI wires ``add_parser`` itself)."""
    p = argparse.ArgumentParser(prog="python -m rlstm_utils.surveillance.cli")
    sub = p.add_subparsers(dest="cmd", required=True)
    add_parser(sub)
    add_sbs_parser(sub)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s", stream=sys.stderr)
    return args.fn(args)


if __name__ == "__main__":
    sys.exit(main())


__all__ = [
    "add_parser",
    "add_service_options",
    "add_sbs_parser",
    "build_service",
    "calibration_data",
    "learned_calibration",
    "main",
    "radius_for",
    "run",
    "run_sbs",
]
