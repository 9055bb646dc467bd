"""The calibration store: the error radii and spreads of each predictor, calibrated once on uav-sim flights and
kept in a file (``--calibration``) or the user's cache, each file naming what it was calibrated for.

:func:`radius_for` gives the radius probe's error radii, :func:`spread_for` the probability probe's spread; a file
made for another predictor, level or flight set is calibrated again (with a warning), a broken one is a DataError
naming it (a broken cache entry is a warning and calibrated again), and every file is written whole or not at all.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import time
from functools import lru_cache
from pathlib import Path

from ..core import paths, validate
from ..core.errors import ConfigError, OutputError
from ..data import simulate
from ..data.schema import DataError
from . import predict
from .conflicts import CAL_LAGS, Radius, calibrate
from .uncertainty import Spread, calibrate_spread

log = logging.getLogger(__name__)

CALIBRATION_SEED, CALIBRATION_TRAJECTORIES = 1000, 40
SPREAD_TRAJECTORIES, SPREAD_LEVEL = 160, 0.9     # the probability probe's calibration flights and level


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


__all__ = ["CALIBRATION_SEED", "CALIBRATION_TRAJECTORIES", "SPREAD_LEVEL", "SPREAD_TRAJECTORIES", "calibration_data",
           "learned_calibration", "radius_for", "spread_file", "spread_for"]
