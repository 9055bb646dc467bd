"""A service with its models, as ``follow`` and every node of ``nodes`` build it, from one typed config.

:class:`FollowConfig` holds the service's settings (:class:`.service.ServiceConfig`, with its tracks and alerts)
and the models': the motion model and its fitted settings, the probe, the radius level, the calibration file
and the plane's origin. Each setting has one home, its config field (:mod:`rlstm_utils.core.settings`): its
default, range, option and help; the command line fills the config (``cli.follow.config_from_args``), library
code builds one directly (:func:`follow_config`), and :func:`build_service` makes the service from it.

>>> cfg = follow_config(predictor="cv", min_h_m=100.0, lookahead_s=(30.0, 60.0))
>>> cfg.predictor, cfg.service.alerts.min_h_m, cfg.service.lookahead_s
('cv', 100.0, (30.0, 60.0))
"""
from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from pathlib import Path

from ..core import settings, validate
from ..core.errors import ConfigError
from ..core.settings import check, setting
from ..core.validate import Rule
from ..predictors import baselines
from . import predict
from .calibration import learned_calibration, radius_for, spread_file, spread_for
from .conflicts import AlertConfig
from .service import Service, ServiceConfig
from .tracks import TrackConfig

log = logging.getLogger(__name__)

PROBES = ("probability", "radius")


@dataclass(frozen=True)
class FollowConfig:
    """The service and its models. ``probe`` is the service's probe (``service.probe`` is replaced by it: a bare
    :class:`ServiceConfig` defaults to the radius probe, which needs no calibration)."""

    service: ServiceConfig = field(default_factory=ServiceConfig)
    probe: str = setting(
        "probability", rule=Rule("choice", "one of " + ", ".join(PROBES), choices=PROBES), option="--probe",
        choices=PROBES,
        help="probability (default): alert on the probability of losing the minima, from each track's own spread; "
             "radius: alert when the minima inflated by both error radii (--level) are infringed")
    predictor: str = setting(
        "kf", rule=Rule("choice", "one of " + ", ".join(sorted(baselines.PHYSICS)), choices=tuple(baselines.PHYSICS)),
        option="--predictor", choices=sorted(baselines.PHYSICS),
        help="motion model (default kf: chosen on validation encounters, docs/surveillance.md)")
    motion_params: Path | None = setting(
        None, option="--motion-params", parse=Path, metavar="FILE",
        help="fitted motion-model settings (baselines.save JSON, e.g. a run's physics.json)")
    level: float = setting(
        0.0, rule=Rule("float", "a number >= 0 and < 1 (0: no error radius)", lo=0, hi=0.999999), option="--level",
        help="with --probe radius: conformal level of the error radius added to the minima for both UAVs (default 0: "
             "the bare minima on the predicted paths; 0.9 alerts every pair within ~1.2 km)")
    calibration: Path | None = setting(
        None, option="--calibration", parse=Path, metavar="FILE",
        help="error radii JSON: read if it exists, else calibrated on uav-sim data and written")
    origin: tuple[float, float] | None = setting(
        None, option="--origin", parse=settings.lat_lon, metavar="LAT,LON",
        help="origin of the local plane and its grid (default: the first report of the first confirmed track); a "
             "negative latitude needs '=': --origin=-33.9,151.2")

    def __post_init__(self):
        if not isinstance(self.service, ServiceConfig):
            raise ConfigError(f"FollowConfig: service must be ServiceConfig, not {self.service!r}")
        for name in ("motion_params", "calibration"):              # a path given as text
            if isinstance(getattr(self, name), str):
                object.__setattr__(self, name, Path(getattr(self, name)))
        o = self.origin
        if o is not None and not (isinstance(o, (tuple, list)) and len(o) == 2 and all(map(validate.finite_number, o))
                                  and abs(o[0]) <= 90 and abs(o[1]) <= 180):
            raise ConfigError(f"FollowConfig: origin must be (latitude, longitude) in degrees, not {o!r}")
        check(self)

    @property
    def service_config(self) -> ServiceConfig:
        """The service's config with this probe."""
        return dataclasses.replace(self.service, probe=self.probe)


# where a setting named by its field lives; FollowConfig first: its ``probe`` is the one a caller means
_LEVELS = ((FollowConfig, ()), (ServiceConfig, ("service",)), (TrackConfig, ("service", "tracks")),
           (AlertConfig, ("service", "alerts")))


def follow_config(base: FollowConfig | None = None, **values) -> FollowConfig:
    """``base`` (default :class:`FollowConfig`) with ``values`` changed, each named by its field wherever it lives:
    ``min_h_m`` (the alerts), ``grid_m`` (the tracks), ``lookahead_s`` (the service), ``predictor`` (here). An
    unknown name is a TypeError; a value out of range a ConfigError naming the field."""
    cfg = base or FollowConfig()
    if not isinstance(cfg, FollowConfig):
        raise TypeError(f"base must be a FollowConfig, not {type(cfg).__name__}")
    left = dict(values)
    for cls, where in _LEVELS:
        mine = {k: left.pop(k) for k in [f.name for f in dataclasses.fields(cls)] if k in left}
        if mine:
            cfg = _replace_at(cfg, where, mine)
    if left:
        raise TypeError(f"no follow setting named {', '.join(sorted(left))}")
    return cfg


def _replace_at(cfg, where: tuple, values: dict):
    if not where:
        return dataclasses.replace(cfg, **values)
    inner = getattr(cfg, where[0])
    return dataclasses.replace(cfg, **{where[0]: _replace_at(inner, where[1:], values)})


def motion_of(cfg: FollowConfig) -> predict.MotionPredictor:
    """The motion model of ``cfg``: its fitted settings (``motion_params``) or the chosen defaults."""
    if cfg.motion_params is not None:
        return predict.MotionPredictor(baselines.load(cfg.motion_params, [cfg.predictor])[cfg.predictor])
    return predict.motion(cfg.predictor)


def build_service(cfg: FollowConfig, alerts_out=None, learned=None) -> Service:
    """The :class:`Service` of ``cfg``, its radii or spreads calibrated or read (:mod:`.calibration`); ``learned``
    (a predictor with ``kind == "learned"``, e.g. :class:`.predict.LearnedAdapter`) gets its own."""
    motion = motion_of(cfg)
    predictors = [motion] if learned is None else [motion, learned]
    radius, spread = {}, {}
    if cfg.probe == "probability":
        if cfg.level > 0:
            log.warning("--level %g is the radius probe's: the probability probe uses each track's own spread "
                        "(give --probe radius to inflate the minima)", cfg.level)
        for p in predictors:
            spread[p.name] = spread_for(p, spread_file(cfg.calibration, p.name))
    else:
        radius[motion.name] = radius_for(motion, cfg.level, cfg.calibration)
        if learned is not None:       # its own radii, cached beside the motion model's
            radius[learned.name] = radius_for(learned, cfg.level, learned_calibration(cfg.calibration, learned.name))
    return Service(cfg.service_config, motion=motion, learned=learned, radius=radius, alerts_out=alerts_out,
                   origin=cfg.origin, spread=spread)


__all__ = ["FollowConfig", "PROBES", "build_service", "follow_config", "motion_of"]
