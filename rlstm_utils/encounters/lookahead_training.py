"""Training the look-ahead network (:mod:`rlstm_utils.predictors.lookahead`): data, protocol, cache.

* **Training flights**: the encounter model's training seeds (:data:`.generator.SEEDS` ``train``:
  1000-1089, :data:`PER_SEED` encounters each, two flights per encounter, every pattern) plus every training
  flight of both bundled datasets (:func:`rlstm_utils.studies.default_model.default_training_data`: simulated
  missions and real ADS-B aircraft, chapter 1's split);
* **early stopping** on seeds 1090-1099 of the same training range (never the validation or test encounters);
* **the choice** whether the network is used at all is made on the validation encounters (seed 2001), where
  it must beat its prior; the test encounters (3001-3002) are only reported, by ``benchmarks/encounters.py``.

Each sample is one report of one flight with at least :data:`.PRIOR_POINTS` reports so far: the window of
its last :data:`.WINDOW` reports (padded with copies of the first), the target its true position (the
simulator's truth where the flight has one, else its reports) interpolated at 10-120 s later, NaN after the
flight's end. The weights are shipped with the package (``rlstm_utils/predictors/weights/``, made by
``python -m rlstm_utils.encounters.lookahead_training``, with their sources, commit, date and machine beside them);
:func:`load_default` uses them when this code made them, else trains once into the user's cache.
"""
from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..data import geo
from ..predictors import lookahead as la
from ..predictors.imm import IMM
from . import generator

log = logging.getLogger(__name__)
PER_SEED = 25
TRAIN_SEEDS, STOP_SEEDS = range(1000, 1090), range(1090, 1100)      # both inside SEEDS["train"]


@dataclass(frozen=True)
class Protocol:
    train_seeds: tuple = tuple(TRAIN_SEEDS)
    stop_seeds: tuple = tuple(STOP_SEEDS)
    per_seed: int = PER_SEED
    bundled: bool = True                # also the bundled datasets' training flights
    fit: la.FitConfig = field(default_factory=la.FitConfig)
    exclude_patterns: tuple = ()        # encounters with a flight of these patterns left out (a held-out family)

    def to_dict(self) -> dict:
        """The protocol's settings; ``exclude_patterns`` only when it holds any, so that the default protocol's
        cache key (and with it the shipped weights) is what it was before the field existed."""
        d = asdict(self)
        if not d["exclude_patterns"]:
            d.pop("exclude_patterns")
        return d


QUICK = Protocol(train_seeds=(1000, 1001), stop_seeds=(1090,), per_seed=4, bundled=False,
                 fit=la.FitConfig(hidden=(32,), epochs=3))


def encounter_flights(seeds, per_seed: int = PER_SEED, exclude=()) -> pd.DataFrame:
    """The flights of ``per_seed`` encounters from each seed, with their ``*_true`` columns; ``exclude``: leave out
    every encounter in which a flight flies one of these patterns."""
    parts = []
    for s in seeds:
        df = generator.draw(per_seed, s)[0]
        if exclude:
            df = df[~df.encounter.isin(df.encounter[df.mission.isin(exclude)])]
        parts.append(df)
    return pd.concat(parts, ignore_index=True)


def windows(df: pd.DataFrame, chunk: int = 20_000):
    """For every report with at least :data:`.PRIOR_POINTS` reports of its flight so far, in chunks: the padded
    windows ``X`` (n, :data:`.WINDOW`, 3), ``T`` (n, W) and the true positions (n, J, 3) at :data:`.LEADS` after
    it (lat/lon/alt; NaN past the flight's end). ``df`` sorted by flight and time."""
    truth = ["lat_true", "lon_true", "alt_true"] if "lat_true" in df else ["lat", "lon", "alt"]
    ids = df.traj_id.to_numpy()
    start = np.r_[0, np.flatnonzero(ids[1:] != ids[:-1]) + 1]
    end = np.r_[start[1:], len(df)]
    flight = np.repeat(np.arange(len(start)), end - start)
    pos = np.arange(len(df)) - start[flight]
    t = df.t.to_numpy(float)
    xyz = df[["lat", "lon", "alt"]].to_numpy(float)
    true = df[truth].to_numpy(float)
    rel = t - t[start][flight]                                # seconds since the flight's first report
    key = flight * 1e6 + rel
    anchors = np.flatnonzero(pos >= la.PRIOR_POINTS - 1)
    leads = np.asarray(la.LEADS)
    for c in range(0, len(anchors), chunk):
        a = anchors[c:c + chunk]
        idx = np.maximum(a[:, None] - la.WINDOW + 1 + np.arange(la.WINDOW), start[flight[a]][:, None])
        want = key[a, None] + leads
        hi = np.searchsorted(key, want)
        hi = np.clip(hi, 1, len(key) - 1)
        lo = hi - 1
        inside = (want <= key[end[flight[a]] - 1][:, None]) & (flight[hi] == flight[a][:, None])
        span = key[hi] - key[lo]
        w = np.where(span > 0, (want - key[lo]) / np.where(span > 0, span, 1), 0.0)
        Y = true[lo] * (1 - w[..., None]) + true[hi] * w[..., None]
        Y[~inside] = np.nan
        yield xyz[idx], t[idx], Y


def samples(df: pd.DataFrame, prior: IMM) -> tuple[np.ndarray, ...]:
    """Features (n, F), residual targets (n, J, 3) in each track's frame, and the prior's 3D errors (n, J)."""
    df = df.sort_values(["traj_id", "t"], kind="stable").reset_index(drop=True)
    xs, ys, es = [], [], []
    for X, T, Y in windows(df):
        x, base, c, s, ref = la.features(X, T, prior)
        e, n, u = geo.geodetic_to_enu(Y[..., 0], Y[..., 1], Y[..., 2], ref[:, None, 0], ref[:, None, 1],
                                      ref[:, None, 2])
        target = np.stack([e, n, u], -1)
        xs.append(x)
        ys.append(la.rotate(target - base, c, s))
        es.append(np.linalg.norm(target - base, axis=-1))
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(es)


def train(protocol: Protocol = Protocol(), log_fn=None) -> tuple[la.LookAhead, dict]:
    """Train the network by ``protocol``: (the predictor, what was trained on and how it went)."""
    from ..studies import default_model

    t0 = time.perf_counter()
    prior = IMM()
    parts = [encounter_flights(protocol.train_seeds, protocol.per_seed, protocol.exclude_patterns)]
    sources = [dict(dataset="encounter-model", seeds=[min(protocol.train_seeds), max(protocol.train_seeds)],
                    per_seed=protocol.per_seed, trajectories=int(parts[0].traj_id.nunique()), reports=len(parts[0]),
                    **({"without_patterns": list(protocol.exclude_patterns)} if protocol.exclude_patterns else {}))]
    if protocol.bundled:
        bundled, listed = default_model.default_training_data()
        parts.append(bundled)
        sources += listed
    x, y, e = samples(pd.concat(parts, ignore_index=True), prior)
    stop = encounter_flights(protocol.stop_seeds, protocol.per_seed, protocol.exclude_patterns)
    xv, yv, ev = samples(stop, prior)
    scale = np.nanmean(e, 0)
    t1 = time.perf_counter()
    net = la.fit(x, y, scale, xv, yv, scale, protocol.fit, log=log_fn)
    err = np.linalg.norm(net(xv).reshape(yv.shape) - yv, axis=-1)      # the frame's rotation keeps lengths
    info = {"sources": sources, "early_stopping": dict(dataset="encounter-model", seeds=list(protocol.stop_seeds),
                                                       samples=len(xv)),
            "samples": len(x), "protocol": protocol.to_dict(), "prepare_s": round(t1 - t0, 1),
            "fit_s": round(time.perf_counter() - t1, 1),
            "stop_error_m": {"prior": np.nanmean(ev, 0).round(1).tolist(), "net": np.nanmean(err, 0).round(1).tolist(),
                             "leads_s": list(la.LEADS)}}
    net.info.update(info)
    return la.LookAhead(net, prior), info


def cache_key(protocol: Protocol) -> str:
    """What the weights depend on: the features' and the prior's code, the encounter model's, the protocol."""
    text = json.dumps({"code": la.code_digest(), "protocol": protocol.to_dict(),
                       "encounters": hashlib.sha256(open(generator.__file__, "rb").read()).hexdigest()[:12]},
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


SHIPPED = Path(__file__).parents[1] / "predictors" / "weights" / "lookahead.npz"


def load_default(protocol: Protocol = Protocol()) -> la.LookAhead:
    """The look-ahead network trained by ``protocol``: the weights shipped with the package when they were made
    by this code and protocol (``python -m rlstm_utils.encounters.lookahead_training`` makes them), else from the user's
    cache, else trained now (about 15 minutes on 2 cores) and cached. With its own spread:
    :func:`.lookahead_spread.load_default`."""
    key = cache_key(protocol)
    if SHIPPED.exists():
        net = la.Net.load(SHIPPED)
        if net.info.get("cache_key") == key:
            return la.LookAhead(net, IMM())
        log.warning("the shipped look-ahead weights were made by other code (%s, not %s): using the user's cache",
                    net.info.get("cache_key"), key)
    # studies.default_model imports torch (~2.5 s): only where the shipped weights are not used
    from ..core import paths
    from ..studies.default_model import training_lock

    folder = paths.cache_dir() / f"lookahead-{key}"
    path = folder / "weights.npz"
    with training_lock(folder):
        if path.exists():
            return la.LookAhead(la.Net.load(path), IMM())
        log.warning("training the look-ahead network (first use, ~15 min; cached in %s)", folder)
        predictor, _ = train(protocol, log_fn=log.info)
        predictor.net.info["cache_key"] = key
        predictor.net.save(path)
        return predictor


def main(argv=None) -> None:
    """Train by the default protocol and write the weights shipped with the package, with where they came from."""
    import argparse

    from ..core import provenance

    ap = argparse.ArgumentParser(description="train the look-ahead network and write the shipped weights")
    ap.add_argument("--out", type=Path, default=SHIPPED)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    protocol = Protocol()
    predictor, info = train(protocol, log_fn=log.info)
    version = provenance.code_version()
    predictor.net.info.update(cache_key=cache_key(protocol), commit=version["commit"], date=version["date"],
                              machine=version["machine"])
    predictor.net.save(args.out)
    log.info("wrote %s: error on the early-stopping flights %s m (prior %s m) at %s s", args.out,
             info["stop_error_m"]["net"], info["stop_error_m"]["prior"], info["stop_error_m"]["leads_s"])


__all__ = ["PER_SEED", "QUICK", "SHIPPED", "STOP_SEEDS", "TRAIN_SEEDS", "Protocol", "cache_key", "encounter_flights",
           "load_default", "main", "samples", "train", "windows"]

if __name__ == "__main__":
    main()
