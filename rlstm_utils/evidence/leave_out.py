"""A held-out flight pattern: the look-ahead network trained without it, judged on encounters with it.

The shipped look-ahead network saw every pattern of the generator in training; whether its gain is learned
pattern by pattern is only shown by leaving one out. Here the network, its spread and the tuned baselines
are fitted by the shipped protocol with every encounter that has a flight of ``pattern`` removed
(:attr:`rlstm_utils.encounters.lookahead_training.Protocol.exclude_patterns`: training, early-stopping and
spread flights); the operating points are chosen on validation encounters without it; the test set is
encounters of the frozen seed :data:`SEED` in which at least one flight flies it. The shipped network,
which did see the pattern, runs beside as the in-distribution reference.

The network is trained once (about 15 minutes on 2 cores) into the user's cache, keyed by the protocol.
"""
from __future__ import annotations

import logging
from pathlib import Path

import pandas as pd

from ..core import paths
from ..data import patterns
from ..encounters import generator
from ..encounters import lookahead_spread as ls
from ..encounters import lookahead_training as lt
from ..feeds import sbs
from ..predictors import lookahead as la
from ..predictors.imm import IMM
from ..surveillance.uncertainty import Spread

log = logging.getLogger(__name__)
PATTERN = "survey"          # the network's largest gain in the project's own encounters
SEED = 5003                 # frozen test seed of the held-out pattern


def protocol(pattern: str = PATTERN) -> lt.Protocol:
    if pattern not in patterns.PATTERNS:
        raise ValueError(f"unknown pattern {pattern!r}: choose from {sorted(patterns.PATTERNS)}")
    return lt.Protocol(exclude_patterns=(pattern,))


def network(pattern: str = PATTERN, log_fn=None) -> ls.LookAheadWithSpread:
    """The look-ahead network and its spread fitted without ``pattern``, named ``lookahead-no-<pattern>``:
    from the user's cache, else trained now and cached."""
    from ..studies.default_model import training_lock

    proto = protocol(pattern)
    key = lt.cache_key(proto)
    folder = paths.cache_dir() / f"lookahead-no-{pattern}-{key}"
    weights, spread = folder / "weights.npz", folder / "spread.npz"
    with training_lock(folder):
        if not (weights.exists() and spread.exists()):
            log.warning("training the look-ahead network without %s (~15 min; cached in %s)", pattern, folder)
            predictor, _ = lt.train(proto, log_fn=log_fn)
            predictor.net.info["cache_key"] = key
            with_spread = ls.fit(predictor, ls.SpreadFit(), proto, log_fn=log_fn)
            folder.mkdir(parents=True, exist_ok=True)
            predictor.net.save(weights)
            with_spread.quantile.save(spread)
    q = ls.QuantileNet.load(spread)
    return ls.LookAheadWithSpread(la.Net.load(weights), IMM(), q, Spread.from_dict(q.info["spread"]),
                                  f"lookahead-no-{pattern}")


def _with_pattern(df: pd.DataFrame, truth: pd.DataFrame, pattern: str, keep: bool):
    has = set(truth.encounter[(truth.pattern_a == pattern) | (truth.pattern_b == pattern)])
    chosen = truth.encounter.isin(has) == keep
    ids = set(truth.encounter[chosen])
    return df[df.encounter.isin(ids)], truth[chosen].reset_index(drop=True)


def validation_feeds(per_seed: int, folder: Path, pattern: str = PATTERN) -> list[tuple[Path, pd.DataFrame]]:
    """The generator's validation encounters without ``pattern``: per seed, its SBS file and truth."""
    out = []
    for seed in generator.SEEDS["validation"]:
        df, truth = _with_pattern(*generator.draw(per_seed, seed), pattern, keep=False)
        path = Path(folder) / f"validation_no_{pattern}_{seed}.sbs"
        sbs.write_sbs(df, path)
        out.append((path, truth))
    return out


def test_feeds(n: int, folder: Path, pattern: str = PATTERN) -> list[tuple[Path, pd.DataFrame]]:
    """The test encounters of seed :data:`SEED` in which a flight flies ``pattern``, from the first ``n`` drawn."""
    df, truth = _with_pattern(*generator.draw(n, SEED), pattern, keep=True)
    path = Path(folder) / f"with_{pattern}_{SEED}.sbs"
    sbs.write_sbs(df, path)
    return [(path, truth.assign(seed=SEED))]


__all__ = ["PATTERN", "SEED", "network", "protocol", "test_feeds", "validation_feeds"]
