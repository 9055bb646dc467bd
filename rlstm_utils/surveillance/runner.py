"""``follow``'s run: a feed through the service to its outputs, with its signals and its exit status.

:class:`RunConfig` is where the reports come from (a receiver, ``sbs``, or a recorded file, ``replay``) and where
the alerts and the status go; :func:`run` opens them in that order -- everything that can fail at start before
the alerts file -- and returns the exit status (docs/surveillance.md).
"""
from __future__ import annotations

import json
import logging
import signal
import sys
import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

from ..core import paths
from ..core.errors import CapacityError, ConfigError, FeedError, FeedLost, OutputError
from ..core.settings import check, setting
from ..core.validate import Rule
from ..data import sources
from ..data.schema import DataError
from ..feeds import feed
from . import sink
from .calibration import learned_calibration, spread_file
from .service import FEED_LOST
from .setup import FollowConfig, build_service, motion_of
from .signals import Signals, Stop

log = logging.getLogger(__name__)

CAPACITY = "capacity"      # why a run ended (and its open alerts closed): traffic denser than the service holds


@dataclass(frozen=True)
class RunConfig:
    """The feed and the outputs of one run (one of ``sbs``, ``beast``, ``replay``)."""

    sbs: str | None = setting(None, option="--sbs", metavar="HOST:PORT",
                              help="SBS-1/BaseStation TCP feed (dump1090/readsb port 30003)")
    beast: str | None = setting(None, option="--beast", metavar="HOST:PORT",
                                help="Beast binary TCP feed, a receiver's native output (dump1090/readsb port 30005), "
                                     "decoded with pyModeS; each message stamped with the time it is read")
    replay: Path | None = setting(None, option="--replay", parse=Path, metavar="FILE",
                                  help="SBS text file or a CSV in the tidy schema")
    time_unit: str = setting("s", rule=Rule("choice", "one of " + ", ".join(sources.TIME_UNITS),
                                            choices=sources.TIME_UNITS),
                             option="--time-unit", choices=sorted(sources.TIME_UNITS),
                             help="unit of a CSV replay's t column (SBS carries its own times)")
    speed: float | None = setting(
        None, rule=Rule("float", "a number from 0.001 to 1e6 (left out: as fast as possible)", lo=0.001, hi=1e6,
                        special=(None,)),
        option="--speed", parse=float, help="replay N times real time (default: as fast as possible)")
    reconnect: int = setting(
        0, rule=Rule("int", "an integer >= 0", lo=0), option="--reconnect",
        help="failed attempts in a row before giving up a live feed (exit 6); an attempt fails unless its connection "
             "delivers at least one whole line (default 0: the first drop ends the run)")
    backoff: float = setting(
        1.0, rule=Rule("float", "a number of seconds >= 0", lo=0), option="--backoff",
        help="wait before reconnecting, seconds: doubled per failed attempt in a row, at most 60 s, each wait times "
             "a random factor in [0.5, 1) (jitter)")
    duration: float | None = setting(
        None, rule=Rule("float", "a number > 0 (left out: to the end)", lo=0, lo_open=True, special=(None,)),
        option="--duration", parse=float, help="stop after S wall seconds")
    alerts: Path | None = setting(
        None, option="--alerts", parse=Path,
        help="append alerts as JSON lines to this file, each line whole and flushed when raised; the file is never "
             "truncated, and one run at a time may write it (a lock); '-': stdout")
    status: Path | None = setting(None, option="--status", parse=Path,
                                  help="write the summary JSON here at exit and on SIGHUP ('-': stdout, at exit)")

    def __post_init__(self):
        check(self)


def run(source: RunConfig, cfg: FollowConfig, learned=None, screen=None) -> int:
    """``follow``: 0 at the end of a replay, after ``duration`` or on SIGTERM, 130 on Ctrl-C (open alerts closed as
    ``stopped`` and the status written either way); a live feed lost for good is FeedLost (exit 6: open alerts
    closed as ``feed_lost``, the status written first, its ``reason`` ``feed_lost``); a missing replay file is a
    DataError (exit 2), a feed that cannot be reached a FeedError (exit 4), an output that cannot be written an
    OutputError (exit 5); traffic denser than the service holds a CapacityError (exit 2: open alerts closed as
    ``capacity``, the status written first). The alerts file is opened only once everything that can fail at start
    has succeeded. ``screen``: the operator's screen (:class:`rlstm_utils.screen.Screen`), started before the
    alerts file is opened (an address in use is an OutputError) and fed after every message."""
    live = source.sbs if source.sbs is not None else source.beast
    address = feed.parse_hostport(live) if live is not None else None               # a bad port: before any work
    _check_outputs(source, cfg, learned)
    if source.replay is not None and not source.replay.exists():
        raise DataError("replay file not found", file=source.replay)
    if source.status is not None and str(source.status) != "-":
        sink.check_writable(sink.status_target(source.status), "--status")   # now, not at exit
    service = build_service(cfg, None, learned)      # calibration, motion-model settings: may fail
    if screen is not None:
        screen.start()
    deadline = None if source.duration is None else time.monotonic() + source.duration
    if source.replay is not None:
        messages = feed.replay(source.replay, source.speed, service.skipped, time_unit=source.time_unit,
                               deadline=deadline, zone=service.config.sbs_zone)
    else:
        host, port = address
        messages = feed.tcp_lines(host, port, reconnect=source.reconnect, backoff=source.backoff, deadline=deadline,
                                  events=service.stats, idle_timeout=service.config.silent_after_s,
                                  counts=service.skipped, cutter=feed.cutter("beast" if source.beast else "sbs",
                                                                              cfg.origin))
    code, lost = 0, None
    with ExitStack() as stack:
        if source.alerts is not None:
            service.alerts.out = (sink.StreamSink(sys.stdout) if str(source.alerts) == "-"
                                  else sink.AlertFile(source.alerts))
            stack.callback(service.alerts.out.close)
        if screen is not None:                   # closed first: its last acknowledgements go to the alerts file
            stack.callback(screen.close, service)

        def rotate():
            log.info("SIGHUP: reopening %s and rewriting the status", source.alerts)
            if service.alerts.out is not None:
                service.alerts.out.reopen()
            write_status(source.status, service.summary(), at_exit=False)

        signals = stack.enter_context(Signals(on_hup=rotate))
        try:
            summary = service.run(messages, duration=source.duration, guard=signals.critical,
                                  observe=None if screen is None else screen.observe)
            if deadline is not None and time.monotonic() >= deadline:     # the feed's own end was the duration
                summary["reason"] = service.reason = "duration"
        except FeedLost as exc:
            log.error("%s: stopping", exc)
            lost, summary = exc, service.stop(FEED_LOST)
        except CapacityError as exc:          # open alerts closed and the status written, then the one line
            lost, summary = exc, service.stop(CAPACITY, process=False)
        except ConnectionError as exc:
            raise FeedError(f"feed {live}: {exc}") from None
        except Stop as stop:
            log.info("%s: stopping", signal.Signals(stop.signum).name)
            summary = service.stop(why="interrupted" if stop.signum == signal.SIGINT else None)
            code = 130 if stop.signum == signal.SIGINT else 0
    write_status(source.status, summary)
    if isinstance(lost, CapacityError):
        raise CapacityError(f"{lost}; open alerts closed with reason {CAPACITY}") from None
    if lost is not None:
        raise FeedLost(f"{lost}; open alerts closed with reason {FEED_LOST}") from None
    if code == 130:
        print("interrupted", file=sys.stderr)
    return code


def _check_outputs(source: RunConfig, cfg: FollowConfig, learned) -> None:
    """The alerts and the status go to different places: not both to stdout, and neither to a file the calibration
    writes beside ``--calibration`` (its spreads and a learned predictor's radii), which would mix them."""
    if str(source.alerts) == "-" and str(source.status) == "-":
        raise ConfigError("--alerts - and --status -: both on stdout, the status would break the alerts' JSON lines; "
                          "give one of them a file")
    if cfg.calibration is None:
        return
    names = {motion_of(cfg).name, *([learned.name] if learned is not None else [])}
    derived = {spread_file(cfg.calibration, n) for n in names} | \
        ({learned_calibration(cfg.calibration, learned.name)} if learned is not None else set())
    for name in ("alerts", "status"):
        path = getattr(source, name)
        if path is not None and str(path) != "-" and any(Path(path).absolute() == d.absolute() for d in derived):
            raise ConfigError(f"--{name} {path} is a file the calibration writes beside --calibration "
                              f"{cfg.calibration}: give another file")


def write_status(path: Path | None, summary: dict, at_exit: bool = True) -> None:
    """The summary JSON to ``path`` (``-``: stdout, at exit only), written whole or not at all."""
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


__all__ = ["RunConfig", "run", "write_status"]
