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

from . import baselines, checkpoints, cleaning, evaluate, geo, hints, metrics, sources
from .config import EvalConfig, OnlineConfig
from .errors import CheckpointError, DataError
from .predictors import FrozenNetwork, MotionPredictor, OnlineRLSTM, registry

log = logging.getLogger(__name__)


def default_checkpoint() -> Path:
    """The last ``adsb-real`` run's models: the history-normalised ones when they exist
    (they do not depend on where the training data were flown), else the default ones."""
    from . import paths

    history = paths.DATA / "history" / "processed" / "adsb-real"
    return history if (history / "scaler.json").exists() else paths.processed_dir("adsb-real")


def default_models(checkpoint: bool = True) -> tuple:
    """What ``evaluate`` runs without ``--models``: this project's learned predictor and the motion
    models, plus -- with a paper checkpoint -- the paper's networks."""
    paper = registry.names(family="paper") if checkpoint else []
    return tuple(["res-rlstm"] + paper + registry.names(family="motion"))


def _warn_far_from_training(frame, clean: pd.DataFrame) -> None:
    """A real check for the frames that need one: distance from a ``train`` frame's region;
    the antimeridian and the poles for frames that work in degrees."""
    lat, lon = clean.lat.to_numpy(), clean.lon.to_numpy()
    if frame.kind == "train":
        d = geo.haversine_m(lat, lon, frame.mean[0], frame.mean[1])
        radius = max(50_000.0, 3 * frame.std[0] * 111_000.0)
        far = d > radius
        if far.any():
            log.warning("%.0f%% of the reports lie more than %.0f km from the centre of this checkpoint's training "
                        "data (normalisation 'train'): its paper networks cannot be expected to work there. The "
                        "learned predictor res-rlstm works in a local frame and is not affected.",
                        100 * far.mean(), radius / 1000)
    if frame.kind in ("train", "history"):
        crosses = bool(clean.groupby("traj_id").lon.agg(lambda v: v.max() - v.min() > 180).any())
        if crosses or (np.abs(lat) > 85).any():
            log.warning("some trajectories %s: the paper networks work in degrees and fail there; use res-rlstm "
                        "or a motion model", "cross the antimeridian" if crosses else "come within 5 deg of a pole")


def build_predictors(checkpoint: Path | None, wanted, cfg: EvalConfig, frame, formulation: str = "next") -> list:
    """The predictors of ``wanted`` (registry names): the paper's from the models saved in
    ``checkpoint``; ``res-rlstm`` and -- without a checkpoint -- the motion models from the default
    learned model (:func:`rlstm_utils.beyond.load_default`)."""
    from . import beyond

    out, loaded = [], {}
    if "res-rlstm" in wanted:
        out.append(beyond.load_default(formulation))
    take = lambda m: m.select(range(min(cfg.repeats or m.n_copies, m.n_copies)))  # noqa: E731
    for name in [n for n in wanted if registry.get(n).family == "paper"]:
        if checkpoint is None:
            raise CheckpointError(f"{name} is one of the paper's networks: pass --checkpoint "
                                  f"data/processed/<dataset> (made by `make report`)")
        arch = "lstm" if name == "rlstm" else name
        if arch not in loaded:
            loaded[arch] = checkpoints.load(checkpoint / "models" / arch)
        model, ck = loaded[arch]
        if name == "rlstm":
            online_cfg = OnlineConfig(iters=cfg.online_iters, window=ck["window"], horizon=ck["horizon"])
            out.append(OnlineRLSTM(take(model), ck["seeds"], online_cfg, frame))
        else:
            out.append(FrozenNetwork(take(model), name))
    folder = checkpoint / "models" if checkpoint else beyond.default_dir(formulation)
    motion = [n for n in wanted if registry.get(n).kind == "motion"]
    out += [MotionPredictor(m) for m in baselines.load(folder / "physics.json", motion).values()]
    order = {n: k for k, n in enumerate(registry.ordered(wanted))}
    return sorted(out, key=lambda p: (p.name == "rlstm", order[p.name]))   # RLSTM last, as before


def summarise(results: pd.DataFrame) -> pd.DataFrame:
    """``summary.csv``: one row per model, sorted by mean geodesic 3D error."""
    a = metrics.axis_summary(results).set_index("model")
    by = results.groupby("model")
    return pd.DataFrame({
        "model": a.index,
        "kind": [registry.kind(m) if m in registry.names() else "" for m in a.index],
        "n_predictions": by.size().reindex(a.index).to_numpy(),
        "j3d_geodesic_m": by.j3d_geodesic_m.mean().reindex(a.index).to_numpy(),
        "mae_north_m": a.mae_north.to_numpy(), "mae_east_m": a.mae_east.to_numpy(),
        "mae_up_m": a.mae_up.to_numpy(),
    }).sort_values("j3d_geodesic_m")


def evaluate_file(data, out, cfg: EvalConfig = EvalConfig()) -> pd.DataFrame:
    """Run the predictors of ``cfg`` on ``data`` and write ``predictions.csv``, ``summary.csv``
    and ``cleaning_log.csv`` into ``out``. Returns the summary.

    Without ``cfg.checkpoint`` it runs this project's learned predictor and the motion models
    (trained on first use on the bundled data, :func:`rlstm_utils.beyond.load_default`); a paper
    checkpoint (``data/processed/<dataset>``, made by ``make report``) adds the paper's networks.
    """
    checkpoint = Path(cfg.checkpoint) if cfg.checkpoint else None
    if checkpoint is not None and not (checkpoint / "scaler.json").exists():
        raise CheckpointError(f"no trained models in {checkpoint}: run `make report` first, "
                              f"or pass --checkpoint data/processed/<dataset>")
    log.info("checkpoint: %s", checkpoint or "none (this project's learned predictor and the motion models)")
    wanted = list(cfg.models or default_models(checkpoint is not None))
    for name in wanted:
        registry.get(name)                     # unknown names: a ConfigError listing the known ones
    raw = sources.read_csv(data, columns=cfg.columns or None, time_unit=cfg.time_unit, alt_unit=cfg.alt_unit)
    hints.unit_hints(raw)                      # logged: feet declared as metres, ms as s, ...
    clean, clog = cleaning.clean(raw, cleaning.CleaningConfig(thin_every=cfg.thin_every, min_points=18))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    clog.table.to_csv(out / "cleaning_log.csv", index=False)
    if clean.empty:
        raise DataError(f"{hints.no_trajectory_hint(raw, clog, 18)} (see {out / 'cleaning_log.csv'})", file=data)
    frame, window, horizon = None, 15, 2
    if checkpoint is not None:
        frame = checkpoints.load_scaler(checkpoint / "scaler.json")
        _, ck = checkpoints.load(checkpoint / "models" / "lstm")
        window, horizon = ck["window"], ck["horizon"]
        _warn_far_from_training(frame, clean)
    predictors = build_predictors(checkpoint, wanted, cfg, frame, cfg.formulation)
    win = evaluate.make_windows(clean, window, horizon, frame)
    results = evaluate.score_predictors(predictors, win, formulation=cfg.formulation)
    results = results.drop(columns=["dataset", "test_name"], errors="ignore")
    results.to_csv(out / "predictions.csv", index=False)
    summary = summarise(results).assign(formulation=cfg.formulation)
    summary.to_csv(out / "summary.csv", index=False)
    return summary
