"""``evaluate``: every predictor, RLSTM included, on a user's own ADS-B file.

The file is read with :func:`rlstm_utils.sources.read_csv` (column mapping,
units), cleaned with the same rules and log as the notebooks, normalised with
the scaler of the checkpoint's training set, and scored exactly like the
test trajectories of chapters 3-4. What runs is one
:class:`~rlstm_utils.config.EvalConfig`.
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pandas as pd

from . import baselines, checkpoints, cleaning, evaluate, hints, metrics, sources
from .config import EvalConfig, OnlineConfig
from .errors import CheckpointError, DataError
from .normalise import COORDS
from .predictors import FrozenNetwork, MotionPredictor, OnlineRLSTM, registry

log = logging.getLogger(__name__)


def default_checkpoint() -> Path:
    """The last ``adsb-real`` run's models: the history-normalised ones when they exist
    (they do not depend on where the training data were flown), else the default ones."""
    from . import paths

    history = paths.DATA / "history" / "processed" / "adsb-real"
    return history if (history / "scaler.json").exists() else paths.processed_dir("adsb-real")


def default_models() -> tuple:
    """What ``evaluate`` runs without ``--models``: the paper's networks and the motion models."""
    return tuple(registry.names(family="paper") + registry.names(family="motion"))


def _warn_far_from_training(frame, clean: pd.DataFrame) -> None:
    if frame.kind != "train":
        return
    z = np.abs(frame.transform(clean[list(COORDS)].to_numpy()).mean(0))
    if z.max() > 5:
        log.warning(
            "the data lie %.0f standard deviations from this checkpoint's training data (normalisation "
            "'train', fitted on another region): its networks cannot be expected to work here. Use a "
            "checkpoint trained with normalisation 'history' (`make report-history`, then "
            "--checkpoint data/history/processed/adsb-real).", z.max())


def build_predictors(checkpoint: Path, wanted, cfg: EvalConfig, frame) -> list:
    """The predictors of ``wanted`` (registry names) from the models saved in ``checkpoint``."""
    nets = [n for n in wanted if registry.get(n).kind == "learned"]
    take = lambda m: m.select(range(min(cfg.repeats or m.n_copies, m.n_copies)))  # noqa: E731
    out, loaded = [], {}
    for name in nets:
        arch = "lstm" if name == "rlstm" else name
        if arch not in loaded:
            loaded[arch] = checkpoints.load(checkpoint / "models" / arch)
        model, ck = loaded[arch]
        if name == "rlstm":
            online_cfg = OnlineConfig(iters=cfg.online_iters, window=ck["window"], horizon=ck["horizon"])
            out.append(OnlineRLSTM(take(model), ck["seeds"], online_cfg, frame))
        else:
            out.append(FrozenNetwork(take(model), name))
    motion = baselines.load(checkpoint / "models" / "physics.json", [n for n in wanted if n not in nets])
    out += [MotionPredictor(m) for m in motion.values()]
    order = {n: k for k, n in enumerate(registry.ordered(wanted))}
    return sorted(out, key=lambda p: (p.name == "rlstm", order[p.name]))   # RLSTM last, as before


def summarise(results: pd.DataFrame) -> pd.DataFrame:
    """``summary.csv``: one row per model, sorted by mean geodesic 3D error.

    ``n_invalid`` counts the predictions that were non-finite or off the globe; they are in
    ``n_predictions`` but left out of every mean (never scored as a placeholder error)."""
    a = metrics.axis_summary(results).set_index("model")
    by = results.groupby("model")
    return pd.DataFrame({
        "model": a.index,
        "kind": [registry.kind(m) if m in registry.names() else "" for m in a.index],
        "n_predictions": by.size().reindex(a.index).to_numpy(),
        "n_invalid": a["invalid"].to_numpy(),
        "j3d_geodesic_m": by.j3d_geodesic_m.mean().reindex(a.index).to_numpy(),
        "mae_north_m": a.mae_north.to_numpy(), "mae_east_m": a.mae_east.to_numpy(),
        "mae_up_m": a.mae_up.to_numpy(),
    }).sort_values("j3d_geodesic_m")


def evaluate_file(data, out, cfg: EvalConfig = EvalConfig()) -> pd.DataFrame:
    """Run the predictors of ``cfg`` on ``data`` and write ``predictions.csv``, ``summary.csv``
    and ``cleaning_log.csv`` into ``out``. Returns the summary."""
    checkpoint = Path(cfg.checkpoint) if cfg.checkpoint else default_checkpoint()
    log.info("checkpoint: %s", checkpoint)
    wanted = list(cfg.models or default_models())
    for name in wanted:
        registry.get(name)                     # unknown names: a ConfigError listing the known ones
    if not (checkpoint / "scaler.json").exists():
        raise CheckpointError(f"no trained models in {checkpoint}: run `make report` first, "
                              f"or pass --checkpoint data/processed/<dataset>")
    raw = sources.read_csv(data, columns=cfg.columns or None, time_unit=cfg.time_unit, alt_unit=cfg.alt_unit)
    hints.unit_hints(raw)                      # logged: feet declared as metres, ms as s, ...
    clean, clog = cleaning.clean(raw, cleaning.CleaningConfig(thin_every=cfg.thin_every, min_points=18))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    clog.table.to_csv(out / "cleaning_log.csv", index=False)
    if clean.empty:
        raise DataError(f"{hints.no_trajectory_hint(raw, clog, 18)} (see {out / 'cleaning_log.csv'})", file=data)
    frame = checkpoints.load_scaler(checkpoint / "scaler.json")
    _warn_far_from_training(frame, clean)
    predictors = build_predictors(checkpoint, wanted, cfg, frame)
    _, ck = checkpoints.load(checkpoint / "models" / "lstm")
    win = evaluate.make_windows(clean, ck["window"], ck["horizon"], frame, partial=True)  # 18 points suffice
    results = evaluate.score_predictors(predictors, win).drop(columns=["dataset", "test_name"], errors="ignore")
    results.to_csv(out / "predictions.csv", index=False)
    summary = summarise(results)
    summary.to_csv(out / "summary.csv", index=False)
    return summary
