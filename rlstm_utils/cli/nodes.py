"""``nodes``: the surveillance service on several nodes over a NATS JetStream broker (docs/scale.md).

``nodes router`` reads the feed (``--replay FILE`` or ``--sbs HOST:PORT``, as ``follow``) and publishes
batches per block; ``nodes node --block B`` runs the service on block B and publishes the alerts it owns;
``nodes alerts --alerts FILE`` writes them as ``follow --alerts`` does; ``nodes local`` starts a broker
(a temporary store), the router, the nodes and the alerts consumer on this machine, on a replayed feed.
Every process of one deployment takes the same layout and service options (``--origin`` is required: all
share one plane and grid). Run alone as ``python -m rlstm_utils.cli.nodes`` (no torch import).
"""
from __future__ import annotations

import argparse
import asyncio
import json
import logging
import subprocess
import sys
import time
from pathlib import Path

log = logging.getLogger("rlstm_utils")

SUBCOMMANDS = ("router", "node", "alerts", "local")
CUTS = {1: ("", ""), 2: ("0", ""), 4: ("0", "0")}     # nodes local --nodes N: cuts through the origin's cell


def _common(p: argparse.ArgumentParser) -> None:
    from ..core import settings
    from ..nodes.layout import LayoutConfig
    from ..surveillance.service import ServiceConfig
    from .follow import LEARNED, add_service_options

    p.add_argument("--broker", default="nats://127.0.0.1:4222", metavar="URL",
                   help="the NATS server (default nats://127.0.0.1:4222; tls://HOST:PORT for TLS)")
    p.add_argument("--token", default=None, help="broker token (or NATS_TOKEN); needed off the loopback "
                                                 "unless --user is given")
    p.add_argument("--user", default=None, help="broker user (or NATS_USER), with --password (or NATS_PASSWORD)")
    p.add_argument("--password", default=None,
                   help="broker password with --user (better NATS_PASSWORD: an option shows in the process list)")
    p.add_argument("--tls-ca", default=None, metavar="FILE", help="certificate authority of a tls:// broker")
    p.add_argument("--key-file", type=Path, default=None, metavar="FILE",
                   help="the deployment key (64 hex digits, a file only its owner can read; or RLSTM_DEPLOYMENT_KEY): "
                        "every member seals what it writes and refuses what is not sealed with it (nodes local "
                        "makes one per run)")
    settings.add_options(p, LayoutConfig)
    settings.add_options(p, ServiceConfig, only=("tick_s", "status_every_s"))
    add_service_options(p)
    p.add_argument("--learned", default=None, choices=LEARNED, metavar="lookahead",
                   help="also run the look-ahead network on tracks with enough reports, as follow --learned lookahead "
                        "or lookahead-hindcast (the halo then covers its 128-report window, 168 with the hindcast); "
                        "'mix' is refused: its per-track online state "
                        "depends on a track's whole life, which a node that sees the track later cannot have")


def add_parser(sub) -> argparse.ArgumentParser:
    from ..core import settings
    from ..nodes.layout import LayoutConfig
    from ..nodes.node import NodeConfig
    from ..nodes.router import RouterConfig
    from ..surveillance.service import ServiceConfig
    from .follow import add_source_options

    p = sub.add_parser("nodes", help="the surveillance service on several nodes over a NATS JetStream broker",
                       description=__doc__.splitlines()[0] + " See docs/scale.md.")
    s = p.add_subparsers(dest="role", required=True)
    r = s.add_parser("router", help="read the feed, publish its batches per block")
    add_source_options(r, only=("time_unit", "speed", "reconnect", "backoff"))     # as follow's
    settings.add_options(r, ServiceConfig, only=("sbs_zone", "silent_after_s", "flush_after_s"))
    settings.add_options(r, RouterConfig)
    n = s.add_parser("node", help="run the service on one block, publish the alerts it owns")
    n.add_argument("--block", required=True, help="the block, 'BX-BY' (0-0 without cuts)")
    n.add_argument("--status", type=Path, default=None, help="write the node's summary JSON here at exit")
    settings.add_options(n, NodeConfig)
    a = s.add_parser("alerts", help="write the nodes' alerts as JSON lines (as follow --alerts)")
    a.add_argument("--alerts", type=Path, required=True, help="append alerts to this file ('-': stdout)")
    from ..screen.server import ScreenConfig
    settings.add_options(a, ScreenConfig)               # the operator's screen of every node's alerts: this process
    loc = s.add_parser("local", help="broker, router, nodes and alerts consumer on this machine, on a replay")
    loc.add_argument("--replay", type=Path, required=True, metavar="FILE", help="SBS text file or a tidy CSV")
    loc.add_argument("--alerts", type=Path, required=True, help="append alerts to this file")
    loc.add_argument("--nodes", type=int, default=None, choices=sorted(CUTS),
                     help="cut the plane through the origin's cell into this many blocks (or give --cut-x/--cut-y)")
    loc.add_argument("--status", type=Path, default=None, help="a folder for each process's summary JSON and log")
    loc.add_argument("--check", action="store_true",
                     help="then run one service on the same replay here (follow --tick-grid) and say whether its "
                          "alerts are the nodes' (exit 1 if not)")
    own = {"router": (RouterConfig,), "node": (NodeConfig,), "alerts": (ScreenConfig,), "local": ()}
    for role, q in zip(own, (r, n, a, loc)):
        _common(q)                  # then every setting is checked from its config field before the role starts
        q.set_defaults(configs=(*q.get_default("configs"), LayoutConfig, *own[role]))
    p.set_defaults(fn=run)
    return p


def _layout(args):
    """The deployment's blocks and halo from the layout options and the service's (:class:`.LayoutConfig`)."""
    import dataclasses

    from ..core import settings
    from ..core.errors import ConfigError
    from ..nodes.layout import LayoutConfig
    from ..surveillance.predict import WINDOW
    from .follow import config_from_args

    if args.origin is None:
        raise ConfigError("nodes need --origin LAT,LON: the router and every node share one plane and grid")
    cfg = settings.from_args(LayoutConfig, vars(args))
    if getattr(args, "nodes", None) in CUTS and args.role == "local":
        if cfg.cut_x or cfg.cut_y:
            raise ConfigError("nodes local --nodes N cuts the plane itself: give --nodes or --cut-x/--cut-y, not both")
        cfg = dataclasses.replace(cfg, cut_x=CUTS[args.nodes][0], cut_y=CUTS[args.nodes][1])
    window = max(WINDOW, _learned_window(args))          # the reports a prediction looks at
    follow = config_from_args(args, tick_grid=True)[0]
    try:
        return cfg.layout(follow.service, follow.origin, window)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def _learned_window(args) -> int:
    """The reports the learned predictor of ``--learned`` looks at (0 without one); ``mix`` is a ConfigError."""
    from ..core.errors import ConfigError

    name = getattr(args, "learned", None)
    if name is None:
        return 0
    if name not in ("lookahead", "lookahead-hindcast"):
        raise ConfigError(f"nodes --learned {name}: not offered on nodes (the online mixture weighs its experts by a "
                          "track's errors over its whole life, which a node that sees the track later cannot have): "
                          "use --learned lookahead, or follow --learned mix in one process")
    from ..predictors.hindcast import EXTRA
    from ..predictors.lookahead import LookAhead

    return int(LookAhead.window) + (EXTRA if name == "lookahead-hindcast" else 0)


def _creds(args) -> dict:
    from ..nodes import broker

    return broker.credentials(args.token, args.user, args.password, args.tls_ca)


def _seal(args):
    from ..nodes.seal import Seal

    return Seal.load(args.key_file)


def _write_json(path: Path | None, summary: dict) -> None:
    from ..core import paths

    text = json.dumps(summary, indent=1, default=str)
    if path is None:
        return
    if str(path) == "-":
        print(text)
        return
    paths.write_atomic(path, lambda tmp: tmp.write_text(text))


def run(args) -> int:
    from ..core import validate
    from ..nodes import broker

    layout = _layout(args)
    if args.role != "local":                     # local starts its own broker
        broker.check_url(args.broker)
        _creds(args)
    for option, path in (("--status", getattr(args, "status", None) if args.role == "node" else None),
                         ("--alerts", getattr(args, "alerts", None) if args.role == "alerts" else None)):
        if path is not None and str(path) != "-":
            validate.check_output_path(option, path)          # now, not after the whole run
    return {"router": _router, "node": _node, "alerts": _alerts, "local": _local}[args.role](args, layout)


def _broker_run(coro, url: str):
    """``asyncio.run(coro)``; the broker lost for good (closed, or gone past the client's reconnects) is one
    BrokerError line (exit 4), not the client's traceback."""
    from nats.errors import Error as NatsError

    from ..nodes import broker

    try:
        return asyncio.run(coro)
    except NatsError as exc:                   # a receiver's ConnectionError is the feed's: the caller says so
        raise broker.BrokerError(f"broker {url}: the connection was lost ({type(exc).__name__}"
                                 f"{': ' + str(exc) if str(exc) else ''})") from None


def _router(args, layout) -> int:
    from collections import Counter

    from ..core import settings
    from ..core.errors import DataError, FeedError
    from ..feeds import feed
    from ..nodes import router
    from .follow import config_from_args

    skipped: Counter = Counter()
    cfg, source = config_from_args(args, tick_grid=True)
    zone, service = cfg.service.sbs_zone, cfg.service
    if source.replay is not None:
        if not source.replay.exists():
            raise DataError("replay file not found", file=source.replay)
        records = feed.replay(source.replay, source.speed, skipped, time_unit=source.time_unit, zone=zone)
    else:
        host, port = feed.parse_hostport(source.sbs or source.beast)
        lines = feed.tcp_lines(host, port, reconnect=source.reconnect, backoff=source.backoff,
                               idle_timeout=service.silent_after_s, counts=skipped,
                               cutter=feed.cutter("beast" if source.beast else "sbs", cfg.origin))
        records = (router.live_records(lines, skipped, zone) if source.sbs else     # None for a heartbeat:
                   (m or None for m in lines))                                      # the router may flush
    r = router.Router(layout, cfg.origin, service.tracks.grid_m, service.tick_s, live=service.live, skipped=skipped,
                      flush_after_s=service.flush_after_s)
    log.info("router: %d blocks %s, halo %d cells of %.0f m", len(layout.blocks()), layout.blocks(), layout.halo,
             args.grid_m)
    give_up = settings.from_args(router.RouterConfig, vars(args)).give_up_s
    try:
        summary = _broker_run(router.route(records, r, args.broker, _seal(args), _creds(args), service.status_every_s,
                                           give_up_s=give_up), args.broker)
    except ConnectionError as exc:                # the feed (a receiver), not the broker
        raise FeedError(f"feed {source.sbs or source.beast}: {exc}") from None
    print(json.dumps(summary))
    return 0


def _node(args, layout) -> int:
    from ..core import settings
    from ..core.errors import ConfigError
    from ..nodes import node
    from ..surveillance.setup import build_service
    from .follow import config_from_args, learned_predictor

    seal = _seal(args)
    service = build_service(config_from_args(args, tick_grid=True)[0], learned=learned_predictor(args.learned))
    try:
        n = node.Node(args.block, layout, service, args.max_speed)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    log.info("node %s: halo %d cells of %.0f m", args.block, layout.halo, args.grid_m)
    own = settings.from_args(node.NodeConfig, vars(args))
    summary = _broker_run(node.run(n, args.broker, seal, _creds(args), snapshot_every=own.snapshot_every),
                          args.broker)
    _write_json(args.status, summary)
    return 0


def _alerts(args, layout) -> int:
    from ..core import settings
    from ..nodes import alerts, fingerprint
    from ..screen.server import Screen, ScreenConfig
    from ..surveillance import sink

    seal = _seal(args)
    out = sink.StreamSink(sys.stdout) if str(args.alerts) == "-" else sink.AlertFile(args.alerts)
    try:
        writer = alerts.Writer(out, *alerts.read_back(None if str(args.alerts) == "-" else args.alerts))
        mine = fingerprint.layout_settings(layout, args.origin, args.grid_m, args.tick)
        web = settings.from_args(ScreenConfig, vars(args))
        screen = None if web.web is None else Screen(web).start()
        try:
            summary = _broker_run(alerts.run(writer, args.broker, layout.blocks(), seal, _creds(args), layout=mine,
                                             observe=None if screen is None else screen.observe), args.broker)
        finally:
            if screen is not None:
                screen.close(writer)
    finally:
        out.close()
    log.info("alerts: %s", summary)
    return 0


def _local(args, layout) -> int:
    """Start a broker on the loopback, the router, one node per block and the alerts consumer, each its own
    process, on a replayed feed; wait for them all. The broker takes only this run's users, one per role, each
    allowed to publish what its role writes (:data:`.broker.ROLE_DENY`), and every member seals with this run's
    deployment key (both made now, handed to the members in their environment, never on a command line),
    unless --key-file gives the key."""
    import os
    import secrets

    from ..core import validate
    from ..core.errors import ConfigError, DataError
    from ..nodes import broker
    from ..nodes.seal import KEY_ENV, Seal

    if str(args.alerts) == "-":
        raise ConfigError("nodes local --alerts -: the alerts consumer is a process of its own, whose output is not "
                          "this terminal; give a file (or run nodes alerts --alerts - yourself)")
    if not args.replay.is_file():
        raise DataError("replay file not found", file=args.replay)
    if args.replay.stat().st_size == 0:                # its router would fail alone, after every process started
        raise DataError("the file is empty", file=args.replay)
    validate.check_output_path("--alerts", args.alerts)
    if args.alerts.exists() and args.alerts.resolve() == args.replay.resolve():
        raise ConfigError(f"--alerts {args.alerts} is the --replay file: the alerts would be appended to the feed")
    if args.status is not None:
        validate.check_output_path("--status", args.status, "folder")
    tail = _tail(args, layout)
    offset = args.alerts.stat().st_size if args.alerts.exists() else 0
    status = args.status
    if status is not None:
        status.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    seal = Seal.load(args.key_file) if args.key_file is not None else Seal.new()
    users = {role: secrets.token_hex(24) for role in broker.ROLE_DENY}      # a credential per role
    env = {k: v for k, v in os.environ.items() if k not in ("NATS_TOKEN", "NATS_USER", "NATS_PASSWORD")}
    env[KEY_ENV] = seal.hex()
    with broker.local_server(users=users, log_file=None if status is None else status / "nats-server.log") as url:
        base = [sys.executable, "-m", "rlstm_utils.cli.nodes"]
        common = ["--broker", url, *tail]

        def start(name, extra):
            out = subprocess.DEVNULL if status is None else open(status / f"{name}.log", "wb")
            role = extra[0]
            return subprocess.Popen([*base, *extra, *common], stdout=out, stderr=out,
                                    env={**env, "NATS_USER": role, "NATS_PASSWORD": users[role]})

        procs = {"alerts": start("alerts", ["alerts", "--alerts", str(args.alerts)])}
        for b in layout.blocks():
            extra = ["node", "--block", b] + ([] if status is None else ["--status", str(status / f"node-{b}.json")])
            procs[f"node-{b}"] = start(f"node-{b}", extra)
        procs["router"] = start("router", ["router", "--replay", str(args.replay)])
        try:
            codes = _wait(procs)
        finally:                                     # interrupted: no process is left behind
            for p in procs.values():
                if p.poll() is None:
                    p.terminate()
                    p.wait()
    bad = {k: v for k, v in codes.items() if v}
    log.info("nodes local: %d blocks, %.1f s, exit codes %s", len(layout.blocks()), time.perf_counter() - t0, codes)
    if bad or not args.check:
        return 1 if bad else 0
    from ..surveillance.conflicts import ACK

    with open(args.alerts, "rb") as f:
        f.seek(offset)
        nodes = sorted(json.dumps(r, sort_keys=True) for r in map(json.loads, f.read().decode().splitlines())
                       if r.get("state") != ACK)                        # an operator's acknowledgement: skipped
    one = _one_service(args)
    same = nodes == one
    print(f"{len(nodes)} alert records from {len(layout.blocks())} node(s); one follow --tick-grid on the same "
          f"replay: {len(one)}; the same records: {'yes' if same else 'NO'}")
    return 0 if same else 1


def _one_service(args) -> list[str]:
    from ..feeds import feed
    from ..surveillance.setup import build_service
    from .follow import config_from_args, learned_predictor

    service = build_service(config_from_args(args, tick_grid=True)[0], learned=learned_predictor(args.learned))
    for rec in feed.replay(args.replay):
        service.step(rec)
    service.finish()
    return sorted(json.dumps(r, sort_keys=True) for r in service.alerts.written)


def _wait(procs: dict) -> dict:
    """Wait for every process; once one fails, stop the others (they would wait for it forever)."""
    while True:
        codes = {name: p.poll() for name, p in procs.items()}
        failed = [name for name, c in codes.items() if c not in (None, 0)]
        if failed:
            log.error("nodes local: %s failed (exit %s): stopping the others", failed[0], codes[failed[0]])
            for p in procs.values():
                if p.poll() is None:
                    p.terminate()
            return {name: p.wait() for name, p in procs.items()}
        if all(c is not None for c in codes.values()):
            return codes
        time.sleep(0.1)


def _tail(args, layout) -> list[str]:
    """The layout and service options every process of the deployment is given."""
    out = ["--cut-x", ",".join(map(str, layout.cuts_x)), "--cut-y", ",".join(map(str, layout.cuts_y)),
           "--halo", str(layout.halo), "--max-speed", str(args.max_speed), "--tick", str(args.tick),
           f"--origin={args.origin[0]!r},{args.origin[1]!r}", "--grid-m", str(args.grid_m),
           "--expire", str(args.expire), "--min-h", str(args.min_h), "--min-v", str(args.min_v),
           "--horizons", ",".join(map(repr, args.horizons)), "--predictor", args.predictor,
           "--level", str(args.level), "--probe", args.probe, "--p-alert", str(args.p_alert),
           "--p-clear", str(args.p_clear), "--pair-correlation", str(args.pair_correlation),
           "--status-every", str(args.status_every)]
    for opt in ("motion_params", "calibration", "learned"):
        if getattr(args, opt) is not None:
            out += [f"--{opt.replace('_', '-')}", str(getattr(args, opt))]
    return out


def main(argv=None) -> int:
    """``python -m rlstm_utils.cli.nodes ROLE ...``: the same as ``python -m rlstm_utils nodes ROLE ...``."""
    from . import run_command

    p = argparse.ArgumentParser(prog="python -m rlstm_utils.cli.nodes")
    add_parser(p.add_subparsers(dest="cmd", required=True))
    args = p.parse_args(["nodes", *(sys.argv[1:] if argv is None else argv)])
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s", stream=sys.stderr)
    return run_command(args)


if __name__ == "__main__":
    import signal

    from . import on_sigterm

    signal.signal(signal.SIGTERM, on_sigterm)       # SIGTERM ends a process like Ctrl-C (exit 130)
    sys.exit(main())
