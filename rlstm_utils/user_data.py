"""``evaluate``: every predictor, RLSTM included, on a user's own ADS-B file.

The file is read with :func:`rlstm_utils.sources.read_csv` (column mapping,
units), cleaned with the same rules and log as the notebooks, normalised with
the scaler of the checkpoint's training set, and scored exactly like the
test trajectories of chapters 3-4. What runs is one
:class:`~rlstm_utils.config.EvalConfig`.
"""
from __future__ import annotations

import datetime
import json
import logging
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from . import baselines, checkpoints, cleaning, evaluate, hints, metrics, sources
from .config import EvalConfig, OnlineConfig
from .errors import CheckpointError, ConfigError, DataError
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


RESULTS = ("predictions.csv", "summary.csv", "cleaning_log.csv", "run.json")   # what evaluate writes


def check_out(out, overwrite: bool = False) -> Path:
    """Refuse an ``--out`` that cannot hold results: a file, a folder under a file, one that
    cannot be written, or one holding earlier results (unless ``overwrite``). Makes its parent."""
    out = Path(out)
    for p in (out, *out.parents):
        if p.exists() and not p.is_dir():
            where = "is a file" if p == out else f"is under {p}, which is a file"
            raise ConfigError(f"--out {out} {where}; give a folder")
    if out.is_dir():
        earlier = [f for f in RESULTS if (out / f).exists()]
        if earlier and not overwrite:
            raise ConfigError(f"--out {out} holds earlier results ({', '.join(earlier)}); "
                              f"pass --overwrite to replace them, or choose another folder")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot create its folder ({exc.strerror or exc})") from None
    for p in (out, out.parent):
        if p.is_dir() and not os.access(p, os.W_OK | os.X_OK):
            raise ConfigError(f"--out {out}: {p} is not writable")
    return out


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


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


def _write_json(path: Path, record: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(record, indent=1, default=str) + "\n")
    os.replace(tmp, path)


def _move_into_place(tmp: Path, out: Path, names) -> None:
    """Move ``names`` from ``tmp`` into ``out``: the whole folder at once when ``out`` is new or
    empty, else file by file with ``summary.csv`` and ``run.json`` last (the stale ones removed first)."""
    if out.is_dir() and not any(out.iterdir()):
        out.rmdir()
    if not out.exists():
        os.replace(tmp, out)
        return
    for stale in ("run.json", "summary.csv"):
        (out / stale).unlink(missing_ok=True)
    for name in sorted(names, key=lambda n: (n in ("summary.csv", "run.json"), n == "run.json")):
        os.replace(tmp / name, out / name)
    shutil.rmtree(tmp, ignore_errors=True)


def evaluate_file(data, out, cfg: EvalConfig = EvalConfig(), overwrite: bool = False,
                  command=None) -> pd.DataFrame:
    """Run the predictors of ``cfg`` on ``data`` and write ``predictions.csv``, ``summary.csv``,
    ``cleaning_log.csv`` and ``run.json`` into ``out``. Returns the summary.

    The files are written into a temporary folder beside ``out`` and moved into place only when
    all are complete. ``out`` holding earlier results is refused unless ``overwrite``. A run that
    fails or is interrupted leaves no ``summary.csv`` or ``predictions.csv`` in ``out`` (earlier
    ones are removed), only ``run.json`` with the outcome and, when cleaning ran, its
    ``cleaning_log.csv``. ``run.json`` records the command, the checkpoint and data (paths and
    sha256), the settings, the package version, the start and end times and the outcome.
    """
    from . import __version__

    out = check_out(out, overwrite)
    checkpoint = Path(cfg.checkpoint) if cfg.checkpoint else default_checkpoint()
    record = dict(command=list(sys.argv) if command is None else list(command), version=__version__,
                  data=dict(path=str(Path(data).resolve()), sha256=_sha256(data) if Path(data).is_file() else None),
                  checkpoint=dict(path=str(checkpoint.resolve()), files=_checkpoint_files(checkpoint)),
                  config=cfg.to_dict(), started=_now(), ended=None, outcome=None)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot write beside it in {out.parent} ({exc.strerror or exc})") from None
    try:
        summary = _evaluate_into(data, tmp, out, checkpoint, cfg)
        record.update(ended=_now(), outcome="ok", n_predictions=int(summary.n_predictions.sum()),
                      n_invalid=int(summary.n_invalid.sum()))
        _write_json(tmp / "run.json", record)
        _move_into_place(tmp, out, RESULTS)
        return summary
    except BaseException as exc:
        outcome = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"error: {exc}"
        record.update(ended=_now(), outcome=outcome)
        try:
            _record_failure(tmp, out, record)
        except OSError as write_error:
            log.debug("could not record the failure in %s: %s", out, write_error)
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _record_failure(tmp: Path, out: Path, record: dict) -> None:
    """A failed run: no results that look current in ``out``; its cleaning log and run.json."""
    out.mkdir(exist_ok=True)
    for stale in ("summary.csv", "predictions.csv", "cleaning_log.csv", "run.json"):
        (out / stale).unlink(missing_ok=True)
    if (tmp / "cleaning_log.csv").exists():
        os.replace(tmp / "cleaning_log.csv", out / "cleaning_log.csv")
    _write_json(out / "run.json", record)


def _evaluate_into(data, tmp: Path, out: Path, checkpoint: Path, cfg: EvalConfig) -> pd.DataFrame:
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
    clog.table.to_csv(tmp / "cleaning_log.csv", index=False)
    if clean.empty:
        raise DataError(f"{hints.no_trajectory_hint(raw, clog, 18)} (see {out / 'cleaning_log.csv'})", file=data)
    frame = checkpoints.load_scaler(checkpoint / "scaler.json")
    _warn_far_from_training(frame, clean)
    _, ck = checkpoints.load(checkpoint / "models" / "lstm")
    if cfg.repeats is not None and cfg.repeats > ck["n_copies"]:
        raise ConfigError(f"--repeats {cfg.repeats}: the checkpoint {checkpoint} holds {ck['n_copies']} "
                          f"pretrained copies; choose 1..{ck['n_copies']} or leave it out for all")
    predictors = build_predictors(checkpoint, wanted, cfg, frame)
    win = evaluate.make_windows(clean, ck["window"], ck["horizon"], frame, partial=True)  # 18 points suffice
    results = evaluate.score_predictors(predictors, win).drop(columns=["dataset", "test_name"], errors="ignore")
    # rows by trajectory id, not file order: the same data in any row order give the same files
    first = {m: k for k, m in enumerate(dict.fromkeys(results.model))}
    results = (results.assign(_m=results.model.map(first), _id=results.traj_id.astype(str))
               .sort_values(["_m", "repeat", "_id", "t", "step"], kind="stable")
               .drop(columns=["_m", "_id"]).reset_index(drop=True))
    results.to_csv(tmp / "predictions.csv", index=False)
    summary = summarise(results)
    summary.to_csv(tmp / "summary.csv", index=False)
    return summary
