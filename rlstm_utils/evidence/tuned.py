"""Tuned baselines: the motion models fitted where the look-ahead network was fitted.

``follow``'s motion models run with their default settings and a spread calibrated on ``uav-sim``
flights, while the look-ahead network and its spread are fitted on the encounter generator's training
seeds: a ratio between the two compares a tuned detector with an untuned one. Here each motion model
gets the network's advantage too:

* its **settings** (the Kalman filter's process and measurement noise; the IMM's, with its turn rate and
  switching probability) by grid search -- each group of :attr:`~rlstm_utils.predictors.kinematics.MotionModel.groups`
  in turn, as chapter 3 fits them -- for the least mean 3D error at the probe's look-aheads (10, 20, 30 s)
  on the flights of training seeds :data:`PARAM_SEEDS`;
* its **spread** (:func:`rlstm_utils.surveillance.uncertainty.calibrate_spread`, the probe's lags and level)
  on the flights of training seeds :data:`SPREAD_SEEDS`, apart from those.

Both sets of seeds lie inside the network's training range
(:data:`rlstm_utils.encounters.lookahead_training.TRAIN_SEEDS`) and never touch the validation or test seeds.
The result is a settings file that ``follow --motion-params`` reads and a spread that
:func:`rlstm_utils.encounters.operating.record` puts in place of the uav-sim one.
"""
from __future__ import annotations

import itertools
import json
import time
from pathlib import Path

import numpy as np

from ..encounters import lookahead_training as lt
from ..predictors import baselines
from ..surveillance import predict
from ..surveillance.calibration import SPREAD_LEVEL
from ..surveillance.conflicts import CAL_LAGS
from ..surveillance.uncertainty import Spread, calibrate_spread, scores_at

PARAM_SEEDS = tuple(lt.TRAIN_SEEDS)[:8]           # 1000-1007
SPREAD_SEEDS = tuple(lt.TRAIN_SEEDS)[8:12]        # 1008-1011
LAGS = (10.0, 20.0, 30.0)


def _cost(model, flights) -> float:
    eh, ev, _, _ = scores_at(predict.MotionPredictor(model), flights, LAGS)
    return float(np.nanmean(np.hypot(eh, ev)))


def fit(name: str, flights) -> tuple[dict, dict]:
    """Grid search of motion model ``name`` on ``flights``: (its settings, the mean 3D error of each tried)."""
    cls = baselines.PHYSICS[name]
    params = dict(cls().params)
    tried = {}
    for group in cls.groups or (tuple(cls.grid),):
        best = None
        for values in itertools.product(*(cls.grid[k] for k in group)):
            p = {**params, **dict(zip(group, values))}
            cost = _cost(cls(**p), flights)
            tried[json.dumps(p, sort_keys=True)] = cost
            if best is None or cost < best[0]:
                best = (cost, p)
        params = best[1]
    return params, tried


def tune(names=("kf", "imm"), per_seed: int = lt.PER_SEED, log=print, exclude=()) -> dict:
    """``name -> {"params", "spread" (a Spread), "error_m" (default and tuned, on the parameter flights)}``;
    ``exclude``: leave out encounters with a flight of these patterns, as the network trained without them."""
    flights = lt.encounter_flights(PARAM_SEEDS, per_seed, exclude)
    spread_flights = lt.encounter_flights(SPREAD_SEEDS, per_seed, exclude)
    out = {}
    for name in names:
        t0 = time.perf_counter()
        params, _ = fit(name, flights)
        model = baselines.PHYSICS[name](**params)
        spread = calibrate_spread(predict.MotionPredictor(model), spread_flights, CAL_LAGS, SPREAD_LEVEL)
        out[name] = {"params": params, "spread": spread,
                     "error_m": {"default": round(_cost(baselines.PHYSICS[name](), flights), 2),
                                 "tuned": round(_cost(model, flights), 2)}}
        if log is not None:
            log(f"  tuned {name} in {time.perf_counter() - t0:.0f} s: {params}, mean 3D error at {LAGS} s "
                f"{out[name]['error_m']['default']} -> {out[name]['error_m']['tuned']} m")
    return out


def save(tuned: dict, folder, tag: str = "") -> dict:
    """Each model's ``follow --motion-params`` file and spread in ``folder`` (names end in ``tag``):
    ``name -> (settings path, spread)``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    for name, t in tuned.items():
        path = folder / f"tuned_{name}{tag}.json"
        baselines.save({name: baselines.PHYSICS[name](**t["params"])}, path, 2)
        (folder / f"tuned_{name}{tag}_spread.json").write_text(json.dumps(
            {**t["spread"].to_dict(), "params_seeds": list(PARAM_SEEDS), "spread_seeds": list(SPREAD_SEEDS),
             "error_m": t["error_m"]}, indent=1))
        out[name] = (path, t["spread"])
    return out


def load_spread(path) -> Spread:
    d = json.loads(Path(path).read_text())
    return Spread.from_dict({k: d[k] for k in ("lags", "horizontal", "vertical", "level", "predictor")})


__all__ = ["LAGS", "PARAM_SEEDS", "SPREAD_SEEDS", "fit", "load_spread", "save", "tune"]
