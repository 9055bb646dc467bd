"""``evaluate``: every predictor, RLSTM included, on a user's own ADS-B file.

The file is read with :func:`rlstm_utils.data.sources.read_csv` (column mapping,
units), cleaned with the same rules and log as the notebooks, normalised with
the scaler of the checkpoint's training set, and scored exactly like the
test trajectories of chapters 3-4. What runs is one
:class:`~rlstm_utils.core.config.EvalConfig`; ``--horizons`` adds the
look-ahead table of :mod:`.horizons` on the same windows.
"""
from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ..core.config import EvalConfig, OnlineConfig
from ..core.errors import CheckpointError, ConfigError, DataError
from ..data import cleaning, geo, hints, sources
from ..learning import checkpoints
from ..predictors import FrozenNetwork, MotionPredictor, OnlineRLSTM, baselines, registry
from . import evaluate, horizons, mergeable, results_folder

log = logging.getLogger(__name__)


def default_models(checkpoint: bool = True) -> tuple:
    """What ``evaluate`` runs without ``--models``: this project's learned predictor (the online
    mixture; the residual network alone, ``res-rlstm``, is 1.2-1.4x the Kalman filter on real flights
    unlike its training data, so it is not in the default set) and the motion models, plus -- with a
    paper checkpoint -- the paper's networks."""
    paper = registry.names(family="paper") if checkpoint else []
    return tuple(["mix"] + paper + registry.names(family="motion"))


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
                        "learned predictor mix works in a local frame and is not affected.",
                        100 * far.mean(), radius / 1000)
    if frame.kind in ("train", "history"):
        crosses = bool(clean.groupby("traj_id").lon.agg(lambda v: v.max() - v.min() > 180).any())
        if crosses or (np.abs(lat) > 85).any():
            log.warning("some trajectories %s: the paper networks work in degrees and fail there; use mix "
                        "or a motion model", "cross the antimeridian" if crosses else "come within 5 deg of a pole")


def build_predictors(checkpoint: Path | None, wanted, cfg: EvalConfig, frame, formulation: str = "next") -> list:
    """The predictors of ``wanted`` (registry names): the paper's from the models saved in
    ``checkpoint``; ``mix``, ``mix-motion``, ``res-rlstm`` and -- without a checkpoint -- the motion
    models from the default learned model (:func:`rlstm_utils.studies.default_model.load_default`)."""
    from . import beyond, default_model

    out, loaded, residual = [], {}, None
    motion = [n for n in wanted if registry.get(n).family == "motion"]
    if {"res-rlstm", "mix", "mix-motion"} & set(wanted) or (motion and checkpoint is None):
        residual = default_model.load_default(formulation)        # its folder holds the fitted motion models too
        out += [residual] if "res-rlstm" in wanted else []
        for name in {"mix", "mix-motion"} & set(wanted):
            mix = default_model.load_mixture(residual.folder, residual, name)
            out.append(mix if name == "mix" else beyond.build_mixture(
                residual, {e.name: e for e in mix.experts[1:]}, residual.choice, name, with_residual=False))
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
    if motion:
        folder = checkpoint / "models" if checkpoint else residual.folder
        out += [MotionPredictor(m) for m in baselines.load(folder / "physics.json", motion).values()]
    order = {n: k for k, n in enumerate(registry.ordered(wanted))}
    return sorted(out, key=lambda p: (p.name == "rlstm", order[p.name]))   # RLSTM last, as before


def summarise(results: pd.DataFrame) -> pd.DataFrame:
    """``summary.csv``: one row per model, sorted by mean geodesic 3D error.

    ``n_invalid`` counts the predictions that were non-finite or off the globe; they are in
    ``n_predictions`` but left out of every mean (never scored as a placeholder error). Every mean is the
    exact mean of its terms rounded once (:mod:`.mergeable`), so the same data give the same bytes however
    the input file orders or interleaves its rows, and a partitioned run merges to the same summary."""
    return mergeable.finish(mergeable.partial(results))



def _sha256(path) -> str | None:
    try:
        return checkpoints.sha256(path)
    except OSError:
        return None


def _checkpoint_files(checkpoint: Path) -> dict:
    files = [checkpoint / "scaler.json"]
    if (checkpoint / "models").is_dir():
        files += sorted(f for f in (checkpoint / "models").iterdir() if f.is_file())
    return {str(f.relative_to(checkpoint)): _sha256(f) for f in files if f.exists()}


def trained(checkpoint) -> Path | None:
    """``--checkpoint`` as a path (None: none), refused in one line unless it holds trained models."""
    if not checkpoint:
        return None
    path = Path(checkpoint)
    if not (path / "scaler.json").exists():
        raise CheckpointError(f"no trained models in {path}: run `make report` first, "
                              f"or pass --checkpoint data/processed/<dataset>")
    return path


def evaluate_file(data, out, cfg: EvalConfig = EvalConfig(), overwrite: bool = False,
                  command=None, lookahead: horizons.Request | None = None) -> pd.DataFrame:
    """Run the predictors of ``cfg`` on ``data`` and write ``predictions.csv``, ``summary.csv``,
    ``cleaning_log.csv`` and ``run.json`` into ``out`` -- and ``horizons.csv`` with ``lookahead``
    (:mod:`.horizons`, on the same windows). Returns the summary.

    The files are written into a temporary folder beside ``out`` and moved into place only when
    all are complete. ``out`` holding earlier results is refused unless ``overwrite``. A run that
    fails or is interrupted leaves no ``summary.csv`` or ``predictions.csv`` in ``out`` (earlier
    ones are removed), only ``run.json`` with the outcome and, when cleaning ran, its
    ``cleaning_log.csv``. ``run.json`` records the command, the checkpoint and data (paths and
    sha256), the settings, the package version, the start and end times and the outcome.
    """
    from .. import __version__

    out = results_folder.check(out, overwrite)
    checkpoint = trained(cfg.checkpoint)
    from . import default_model

    record = dict(command=list(sys.argv) if command is None else list(command), version=__version__,
                  default_model=str(default_model.default_location(cfg.formulation)),
                  data=dict(path=str(Path(data).resolve()), sha256=_sha256(data) if Path(data).is_file() else None),
                  checkpoint=dict(path=str(checkpoint.resolve()) if checkpoint else None,
                                  files=_checkpoint_files(checkpoint) if checkpoint else {}),
                  config=cfg.to_dict(), started=results_folder.now(), ended=None, outcome=None)
    if lookahead is not None:
        record.update(horizons_s=list(lookahead.seconds), horizons_level=lookahead.level)
    with results_folder.writing(out, record) as tmp:
        summary = _evaluate_into(data, tmp, out, checkpoint, cfg, lookahead)
        record.update(outcome="ok", n_predictions=int(summary.n_predictions.sum()),
                      n_invalid=int(summary.n_invalid.sum()))
    return summary


def _next_reports(predictors: list, win, cfg: EvalConfig, tmp: Path) -> pd.DataFrame:
    """``predictions.csv`` and ``summary.csv`` of ``predictors`` at the next reports; the summary."""
    results = evaluate.score_predictors(predictors, win, formulation=cfg.formulation)
    results = results.drop(columns=["dataset", "test_name"], errors="ignore")
    # rows by trajectory id, not file order: the same data in any row order give the same files
    first = {m: k for k, m in enumerate(dict.fromkeys(results.model))}
    results = (results.assign(_m=results.model.map(first), _id=results.traj_id.astype(str))
               .sort_values(["_m", "repeat", "_id", "t", "step"], kind="stable")
               .drop(columns=["_m", "_id"]).reset_index(drop=True))
    results.to_csv(tmp / "predictions.csv", index=False)
    summary = summarise(results).assign(formulation=cfg.formulation)
    summary.to_csv(tmp / "summary.csv", index=False)
    return summary


def _evaluate_into(data, tmp: Path, out: Path, checkpoint: Path | None, cfg: EvalConfig,
                   lookahead: horizons.Request | None = None) -> pd.DataFrame:
    log.info("checkpoint: %s", checkpoint or "none (this project's learned predictor and the motion models)")
    wanted = list(cfg.models or default_models(checkpoint is not None))
    for name in wanted:
        registry.get(name)                     # unknown names: a ConfigError listing the known ones
    raw = sources.read_csv(data, columns=cfg.columns or None, time_unit=cfg.time_unit, alt_unit=cfg.alt_unit)
    hints.unit_hints(raw, time_unit=cfg.time_unit)   # logged: feet declared as metres, ms as s, ...
    clean, clog = cleaning.clean(raw, cleaning.CleaningConfig(thin_every=cfg.thin_every, min_points=18))
    clog.table.to_csv(tmp / "cleaning_log.csv", index=False)
    if clean.empty:
        why = hints.no_trajectory_hint(raw, clog, 18, cfg.time_unit)
        raise DataError(f"{why} (see {out / 'cleaning_log.csv'})", file=data)
    frame, window, horizon = None, 15, 2
    if checkpoint is not None:
        frame = checkpoints.load_scaler(checkpoint / "scaler.json")
        _warn_far_from_training(frame, clean)
        _, ck = checkpoints.load(checkpoint / "models" / "lstm")
        window, horizon = ck["window"], ck["horizon"]
        if cfg.repeats is not None and cfg.repeats > ck["n_copies"]:
            raise ConfigError(f"--repeats {cfg.repeats}: the checkpoint {checkpoint} holds {ck['n_copies']} "
                              f"pretrained copies; choose 1..{ck['n_copies']} or leave it out for all")
    predictors = build_predictors(checkpoint, wanted, cfg, frame, cfg.formulation)
    win = evaluate.make_windows(clean, window, horizon, frame, partial=True)  # 18 points suffice
    summary = pd.DataFrame({"model": [], "n_predictions": [], "n_invalid": []})
    if predictors:                             # none: the look-ahead network alone, scored at --horizons only
        summary = _next_reports(predictors, win, cfg, tmp)
    if lookahead is not None:
        t0 = time.perf_counter()
        at, radii = lookahead.predictors()
        t1 = time.perf_counter()
        horizons.table(at, win, lookahead.seconds, radii, lookahead.level).to_csv(tmp / horizons.FILE, index=False)
        log.info("--horizons: %d predictors at %d look-aheads from %d points in %.1f s (radii %.1f s)", len(at),
                 len(lookahead.seconds), len(win), time.perf_counter() - t0, t1 - t0)
    return summary
