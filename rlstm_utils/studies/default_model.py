"""The default learned model: how a residual predictor is saved and loaded, where the default one lives
(shipped with the package, or the user's cache), training it on first use and shipping it.

The default model is chapter 6's protocol (:mod:`.beyond`: settings chosen on validation flights, then
rebuilt on every training flight) run on the training flights of both bundled datasets
(:func:`default_training_data`); it is what ``evaluate`` and ``follow --learned mix`` use. A copy made by
this code ships in ``rlstm_utils/predictors/weights/mix-<formulation>/`` (``python -m
rlstm_utils.studies.default_model`` writes it); a change of the code that trains it or makes its data
(:data:`CODE`) retrains it on first use into the user's cache instead.
"""
from __future__ import annotations

import fcntl
import json
import logging
from contextlib import contextmanager
from pathlib import Path

import pandas as pd

from ..core.config import BeyondConfig, OnlineConfig
from ..learning import checkpoints
from ..learning.checkpoints import CheckpointError
from ..predictors import MotionPredictor, baselines
from ..predictors.residual import LocalFrame, ResidualPredictor
from . import beyond, evaluate

log = logging.getLogger(__name__)

# the code the default model's cache key covers: its training, its priors, and the making of its data
CODE = ("studies/beyond.py", "studies/default_model.py", "learning/training.py", "learning/online.py",
        "learning/_kernels.c", "learning/_imm.c", "predictors/residual.py", "predictors/imm.py",
        "predictors/kinematics.py", "predictors/baselines.py", "data/cleaning.py", "data/geo.py", "data/simulate.py",
        "data/sources.py", "data/split.py")


def save(p: ResidualPredictor, folder, cfg: BeyondConfig, choice: dict, sources: list) -> Path:
    """The predictor as a checkpoint (``residual.pt`` / ``.json``) with its frame, choice and data sources."""
    folder = Path(folder)
    checkpoints.save(p.model, folder / "residual", seeds=p.seeds, frame=p.frame.to_dict(), beyond=cfg.to_dict(),
                     choice=choice, name=p.name, sources=sources,
                     online=p.online_cfg.to_dict() if p.online_cfg else None)
    return folder


def load_mixture(folder, residual: ResidualPredictor | None = None, name: str = "mix"):
    """The online mixture of a checkpoint folder saved by :func:`load_default` (``residual.json``
    with its validation choice, ``physics.json`` with the motion models); ``residual``: the
    folder's network, already loaded (shared, so it predicts once)."""
    folder = Path(folder)
    residual = residual or load(folder)
    choice = residual.choice or {}
    if not (folder / "physics.json").exists():
        raise CheckpointError("no motion models (physics.json) beside the residual network", file=folder)
    if not choice.get("mixture"):
        raise CheckpointError("this checkpoint has no online-mixture settings (made by an older version); "
                              "delete the folder to train it again", file=folder / "residual.json")
    motion = {n: MotionPredictor(m) for n, m in
              baselines.load(folder / "physics.json", choice["mixture"]["experts"][1:]).items()}
    return beyond.build_mixture(residual, motion, choice, name)


def load_default_mixture(formulation: str = "next", cfg: BeyondConfig = BeyondConfig(), name: str = "mix"):
    """The online mixture over :func:`load_default`'s network and the motion models beside it."""
    residual = load_default(formulation, cfg)
    return load_mixture(residual.folder, residual, name)


def load(folder) -> ResidualPredictor:
    """A predictor saved by :func:`save`."""
    model, ck = checkpoints.load(Path(folder) / "residual")
    if "frame" not in ck:
        raise CheckpointError("not a residual-predictor checkpoint (no frame)", file=Path(folder) / "residual.json")
    online = OnlineConfig.from_dict(ck["online"]) if ck.get("online") else None
    p = ResidualPredictor(ck.get("name", "res-rlstm"), model, LocalFrame.from_dict(ck["frame"]), ck["seeds"], online)
    p.choice = ck.get("choice")             # what validation chose (prior, k, the online mixture's settings)
    p.folder = Path(folder)                 # where it came from: its motion models are saved beside it
    return p


DEFAULT_SOURCES = ("adsb-real", "uav-sim")


def default_dir(formulation: str = "next", cfg: BeyondConfig = BeyondConfig()) -> Path:
    """Where the default model is cached: keyed by the version, the settings and the source of the code that
    trains it and makes its data (:data:`CODE`), so a changed training path or cleaning never reuses a stale
    model."""
    import hashlib

    from .. import __version__
    from ..core import paths

    here = Path(__file__).parents[1]
    code = b"".join((here / f).read_bytes() for f in CODE)
    key = hashlib.sha256(code + json.dumps(cfg.to_dict(), sort_keys=True, default=str).encode()).hexdigest()[:12]
    return paths.cache_dir() / f"beyond-{__version__}-{formulation}-{key}"


def default_training_data() -> tuple[pd.DataFrame, list]:
    """The training trajectories of both bundled datasets, cleaned and split as chapter 1 does
    (paper settings, seed 0); the test flights are left out. Returns ``(df, sources)``."""
    from ..data import cleaning, simulate, sources, split

    parts, listed = [], []
    for ds in DEFAULT_SOURCES:
        raw = sources.adsb_real() if ds == "adsb-real" else simulate.simulate(n_trajectories=74, seed=0)
        clean, _ = cleaning.clean(raw, cleaning.CleaningConfig(thin_every=2 if ds == "adsb-real" else 1))
        sp = split.split_by_flight(clean, 67, 7, 21, 26, seed=0)
        ids = set(sp.traj_id[sp.role == "train"])
        part = clean[clean.traj_id.isin(ids)].assign(traj_id=lambda d, ds=ds: ds + ":" + d.traj_id.astype(str),
                                                       flight_id=lambda d, ds=ds: ds + ":" + d.flight_id.astype(str))
        parts.append(part)
        listed.append(dict(dataset=ds, trajectories=int(part.traj_id.nunique()), reports=len(part),
                           split="training flights of chapter 1 (seed 0)"))
    return pd.concat(parts, ignore_index=True), listed


SHIPPED = Path(__file__).parents[1] / "predictors" / "weights"


def shipped_dir(formulation: str = "next") -> Path:
    """The default model shipped with the package for ``formulation`` (``python -m rlstm_utils.studies.default_model``
    writes it): a copy of :func:`default_dir`'s folder, with ``made.json`` naming that folder and where and when
    it was trained."""
    return SHIPPED / f"mix-{formulation}"


def default_location(formulation: str = "next", cfg: BeyondConfig = BeyondConfig()) -> Path:
    """Where :func:`load_default` reads the default model from: the shipped folder when this code and ``cfg``
    made it, else the user's cache (:func:`default_dir`)."""
    folder, shipped = default_dir(formulation, cfg), shipped_dir(formulation)
    made = shipped / "made.json"
    if made.exists() and json.loads(made.read_text()).get("folder") == folder.name:
        return shipped
    return folder


def load_default(formulation: str = "next", cfg: BeyondConfig = BeyondConfig()) -> ResidualPredictor:
    """The default learned predictor: the one shipped with the package when this code and ``cfg`` made it,
    else trained on first use on the bundled data's training flights (about a minute), then cached in
    ``~/.cache/rlstm_utils`` (``RLSTM_CACHE`` moves it)."""
    folder = default_location(formulation, cfg)
    if folder.parent == SHIPPED:
        return load(folder)
    with training_lock(folder):      # two processes at first use: one trains, the other waits and loads it
        return _load_or_train(folder, formulation, cfg)


def ship_default(formulations=("next", "at")) -> list[Path]:
    """Train (or take from the user's cache, made by the same code) the default model of each formulation
    and copy it to :func:`shipped_dir` with ``made.json``: the cache folder's name, commit, date, machine."""
    import shutil

    from ..core import provenance

    version, out = provenance.code_version(), []        # before anything is written
    for formulation in formulations:
        folder = default_dir(formulation)
        with training_lock(folder):
            _load_or_train(folder, formulation, BeyondConfig())
        target = shipped_dir(formulation)
        shutil.rmtree(target, ignore_errors=True)
        target.mkdir(parents=True)
        for name in ("residual.pt", "residual.json", "physics.json", "validation.json"):
            shutil.copyfile(folder / name, target / name)
        (target / "made.json").write_text(json.dumps({"folder": folder.name, **version},
                                                     indent=1) + "\n")
        out.append(target)
    return out


@contextmanager
def training_lock(folder: Path):
    """An exclusive lock (``flock``) on ``<folder>.lock`` for the ``with`` block."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    with open(folder.with_name(folder.name + ".lock"), "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        yield


def _load_or_train(folder: Path, formulation: str, cfg: BeyondConfig) -> ResidualPredictor:
    if (folder / "residual.json").exists() and (folder / "physics.json").exists():
        try:
            return load(folder)
        except CheckpointError as exc:
            log.warning("cached default model unusable (%s); training it again", exc)
    log.info("training the default learned predictor on the bundled data (first use; cached in %s)", folder)
    train, listed = default_training_data()
    choice, table = beyond.tune(train, cfg, formulation)
    p = beyond.build(train, choice, cfg)
    p.folder = folder
    save(p, folder, cfg, choice, listed)
    tw = evaluate.train_windows(train, beyond.WINDOW, 2)          # the motion models, fitted on the same flights
    baselines.save({n: MotionPredictor.named(n).fit(tw).model for n in baselines.PHYSICS}, folder / "physics.json", 2)
    (folder / "validation.json").write_text(json.dumps(table.to_dict(orient="records"), indent=1))
    return p


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    for path in ship_default():
        log.info("wrote %s", path)
