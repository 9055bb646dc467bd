"""``follow``: the data processing centre -- follow an SBS feed, predict every UAV, raise conflict alerts.

The parser is made from the settings' config fields (:mod:`rlstm_utils.core.settings`): each option's default,
range and help live in :class:`~rlstm_utils.surveillance.runner.RunConfig`,
:class:`~rlstm_utils.surveillance.setup.FollowConfig`, :class:`~rlstm_utils.surveillance.service.ServiceConfig`,
:class:`~rlstm_utils.surveillance.tracks.TrackConfig` and :class:`~rlstm_utils.surveillance.conflicts.AlertConfig`;
:func:`config_from_args` is the one bridge from the parsed options to them.
"""
from __future__ import annotations

LEARNED = ("mix", "lookahead", "lookahead-hindcast")

DESCRIPTION = (
    "The data processing centre of the paper's Fig. 1: read SBS (BaseStation) messages from a receiver "
    "(--sbs HOST:PORT; its Beast binary: --beast HOST:PORT) or a recorded file (--replay: SBS text or a tidy "
    "CSV), keep one cleaned track per UAV, predict every UAV at each report and raise conflict alerts (JSON "
    "lines); --web HOST:PORT serves the operator's screen. Bad lines are counted by kind and skipped. Exit "
    "status: 0 at the end of a replay, after --duration or on SIGTERM; 2 bad data or settings; 3 motion-model "
    "settings; 4 a feed that cannot be reached (or never sends a whole line); 5 an output that cannot be "
    "written; 6 a live feed lost for good (closed or silent, --reconnect used up; the final status says reason "
    "feed_lost); 130 Ctrl-C. See docs/surveillance.md.")

# the feed and the live batch settings of follow (a node's come from its router)
FEED = ("sbs_zone", "silent_after_s", "status_every_s", "tick_grid", "flush_after_s")
SOURCE = ("sbs", "beast", "replay")


def _configs():
    from ..surveillance.conflicts import AlertConfig
    from ..surveillance.runner import RunConfig
    from ..surveillance.service import ServiceConfig
    from ..surveillance.setup import FollowConfig
    from ..surveillance.tracks import TrackConfig

    return AlertConfig, TrackConfig, ServiceConfig, FollowConfig, RunConfig


def add_service_options(p) -> None:
    """The options of the service and its models, shared by ``follow`` and every role of ``nodes``: the plane,
    the tracks, the alerts, the look-aheads, the motion model and the probe."""
    from ..core import settings

    alert, track, service, follow, _ = _configs()
    settings.add_options(p, track)                       # --grid-m, --expire
    settings.add_options(p, follow)                      # --probe, --predictor, --motion-params, --level, ...
    settings.add_options(p, service, only=("lookahead_s",))
    settings.add_options(p, alert)                       # --min-h, --min-v, --p-alert, --p-clear, ...
    p.set_defaults(configs=_configs())                   # checked from their fields before the command runs


def add_source_options(p, only=None) -> None:
    """``--sbs``, ``--beast`` or ``--replay`` (one of them), and the other options of :class:`RunConfig`
    (``only``: these)."""
    from ..core import settings

    run = _configs()[-1]
    settings.add_options(p.add_mutually_exclusive_group(required=True), run, only=SOURCE)
    rest = [f.name for f in settings.options(run).values() if f.name not in SOURCE]
    settings.add_options(p, run, only=[n for n in rest if only is None or n in only])


def add_parser(sub):
    from ..core import settings

    p = sub.add_parser("follow", help="follow an ADS-B feed (SBS), predict every UAV, raise conflict alerts",
                       description=DESCRIPTION)
    add_source_options(p)
    settings.add_options(p, _configs()[2], only=FEED)
    add_service_options(p)
    from ..screen.server import ScreenConfig
    settings.add_options(p, ScreenConfig)                # --web, --web-token, --web-tiles: this process only
    p.add_argument("--learned", nargs="?", const="mix", default=None, choices=LEARNED,
                   metavar="{mix,lookahead,lookahead-hindcast}",
                   help="also run one of this project's learned predictors on tracks with enough points (the motion "
                        "model covers the rest): 'mix' (the default when no name is given) is chapter 6's online "
                        "mixture, a residual network and the motion models weighted per track by their errors on its "
                        "reports; 'lookahead' is chapter 8's network for 10-120 s ahead, a residual over the IMM seen "
                        "through two minutes of history (tracks with fewer than 15 reports: --predictor); "
                        "'lookahead-hindcast' is that network used on a track only while its own prediction of the "
                        "track's latest report from 20 s before was no worse than --predictor's (docs/evidence.md). "
                        "They ship with the package (trained again on first use and cached if their training code "
                        "changed)")
    return p


def config_from_args(args, **service):
    """The one bridge from parsed options to the typed configs: ``(FollowConfig, RunConfig)`` of ``follow`` (or
    of a node: ``service`` fixes ServiceConfig fields the command has no option for, e.g. ``tick_grid=True``).
    A value out of range is a ConfigError naming its option."""
    from ..core import settings

    alert, track, service_cls, follow, run = _configs()
    given = vars(args)
    live = given.get("sbs") is not None or given.get("beast") is not None
    cfg = settings.from_args(service_cls, given, tracks=settings.from_args(track, given),
                             alerts=settings.from_args(alert, given), **{"live": live, **service})
    return settings.from_args(follow, given, service=cfg), settings.from_args(run, given)


def learned_predictor(name: str | None):
    """The learned predictor ``follow --learned name`` runs (None for none)."""
    if name is None:
        return None
    if name in ("lookahead", "lookahead-hindcast"):
        from ..encounters import lookahead_spread
        from ..predictors.hindcast import Hindcast

        net = lookahead_spread.load_default()            # the network with its own spread
        return net if name == "lookahead" else Hindcast(net)
    from ..studies.default_model import load_default_mixture
    from ..surveillance.mixture_adapter import MixtureAdapter

    return MixtureAdapter(load_default_mixture("at"))


def run(args) -> int:
    from ..core import settings
    from ..screen.server import Screen, ScreenConfig
    from ..surveillance import runner

    cfg, source = config_from_args(args)
    web = settings.from_args(ScreenConfig, vars(args))
    return runner.run(source, cfg, learned=learned_predictor(args.learned),
                      screen=None if web.web is None else Screen(web))
