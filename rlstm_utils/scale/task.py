"""One task: read, clean and score one partition of flights with every predictor in lockstep."""
from __future__ import annotations

import logging
import pickle
import time

import pandas as pd

from ..core.errors import DataError
from ..data import cleaning, hints
from ..studies import evaluate, mergeable
from .inputs import Partition, load_partition

# the cleaning log's rows in the order the rules run (then by trajectory): the same for any partitioning
RULES = ("missing", "non_finite", "out_of_range", "duplicate_time", "backwards_time", "frozen_position", "spike",
         "spoof", "gap", "thin", "segment", "too_short")

_MODELS: dict = {}          # per worker process: the unpickled predictors, by content, latest last
KEEP_MODELS = 4             # sets kept per worker: a sweep interleaves a few settings' predictors


def load_models(blob: bytes) -> list:
    """The predictors from the client's pickle, unpickled once per worker process and kept
    (the :data:`KEEP_MODELS` most recently used sets, so a sweep's settings do not evict each other)."""
    key = hash(blob)
    if key not in _MODELS:
        while len(_MODELS) >= KEEP_MODELS:
            _MODELS.pop(next(iter(_MODELS)))
        _MODELS[key] = pickle.loads(blob)
    _MODELS[key] = _MODELS.pop(key)          # most recently used last
    return _MODELS[key]


class _Collect(logging.Handler):
    """The warnings a task logs (unit hints, far from training), sent back to the client."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record):
        self.messages.append(record.getMessage())


def online_iterations(predictor, win) -> int:
    """Model-iterations one predictor spends on ``win``: online Adam iterations x copies x steps
    (0 for motion models and frozen networks)."""
    cfg = getattr(predictor, "online_cfg", None) or (getattr(predictor, "cfg", None)
                                                     if getattr(predictor, "pretrained", None) is not None else None)
    model = getattr(predictor, "model", None) or getattr(predictor, "pretrained", None)
    if cfg is None or model is None:
        return 0
    return int(cfg.iters) * int(model.n_copies) * len(win)


def sort_results(results: pd.DataFrame, model_order) -> pd.DataFrame:
    """Rows by model (predictor order), repeat, trajectory id, t, step -- as ``evaluate`` writes them."""
    first = {m: k for k, m in enumerate(model_order)}
    return (results.assign(_m=results.model.map(first), _id=results.traj_id.astype(str))
            .sort_values(["_m", "repeat", "_id", "t", "step"], kind="stable")
            .drop(columns=["_m", "_id"]).reset_index(drop=True))


def sort_log(table: pd.DataFrame) -> pd.DataFrame:
    rank = {r: k for k, r in enumerate(RULES)}
    return (table.assign(_r=table.rule.map(rank).fillna(len(RULES)), _id=table.traj_id.astype(str))
            .sort_values(["_r", "_id"], kind="stable").drop(columns=["_r", "_id"]).reset_index(drop=True))


def evaluate_partition(part: Partition, models, cfg, window: int = 15, horizon: int = 2, frame=None,
                       origin=None, summary: bool = False, rows: bool = True) -> dict:
    """Clean and score the flights of ``part``: ``results`` (the rows of ``predictions``, sorted as
    ``evaluate`` sorts them; None with ``rows=False``), ``cleaning_log``, and what it cost (seconds,
    reports, model-iterations); with ``summary``, also ``sums``: the partition's exact summary sums
    (:func:`rlstm_utils.studies.mergeable.partial`), which add up to ``summary.csv`` over partitions.

    ``models``: the predictors, or the pickle of them (:func:`load_models`)."""
    from ..studies.user_data import _warn_far_from_training

    tic = time.perf_counter()
    predictors = load_models(models) if isinstance(models, bytes) else models
    collect = _Collect()
    root = logging.getLogger("rlstm_utils")
    root.addHandler(collect)
    try:
        raw = load_partition(part, cfg.columns or None, cfg.time_unit, cfg.alt_unit, origin)
        hints.unit_hints(raw, time_unit=cfg.time_unit)
        clean, clog = cleaning.clean(raw, cleaning.CleaningConfig(thin_every=cfg.thin_every, min_points=18))
        results, iters, n_windows = None, 0, 0
        if not clean.empty:
            if frame is not None:
                _warn_far_from_training(frame, clean)
            try:
                win = evaluate.make_windows(clean, window, horizon, frame, partial=True)
            except DataError:
                win = None                 # no flight of this partition long enough: nothing to score
            if win is not None:
                results = evaluate.score_predictors(predictors, win, formulation=cfg.formulation)
                results = results.drop(columns=["dataset", "test_name"], errors="ignore")
                results = sort_results(results, [p.name for p in predictors])
                iters, n_windows = sum(online_iterations(p, win) for p in predictors), len(win)
    finally:
        root.removeHandler(collect)
    extra = {}
    if summary:
        extra["sums"] = mergeable.partial(results) if results is not None else {}
    if not rows:
        results = None
    return dict(number=part.number, results=results, cleaning_log=sort_log(clog.table), **extra,
                flights=len(part.flights), reports=len(raw), trajectories=int(clean.traj_id.nunique()),
                windows=n_windows,
                model_iterations=iters, seconds=time.perf_counter() - tic, warnings=collect.messages)
