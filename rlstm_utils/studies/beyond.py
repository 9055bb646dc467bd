"""Beyond the paper (chapter 6): build the residual predictor, choose its settings on validation
flights only, save it, load it, and the default model that ``evaluate`` uses.

The protocol, so that nothing is tuned on test data:

1. the training trajectories are split **by flight** into a fitting part and a
   validation part (``BeyondConfig.val_fraction``);
2. every candidate -- each prior of ``BeyondConfig.priors``, frozen or retrained
   online with each k of ``BeyondConfig.online_iters`` -- is fitted on the
   fitting part and scored on the validation part (:func:`tune`);
3. the best candidate is rebuilt on the whole training set (:func:`build`) and
   only then scored on the test trajectories, once.
"""
from __future__ import annotations

import fcntl
import json
import logging
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from ..core.config import BeyondConfig, OnlineConfig, TrainConfig
from ..learning import checkpoints, models, training
from ..learning.checkpoints import CheckpointError
from ..predictors import MotionPredictor, baselines, mixture
from ..predictors.residual import LocalFrame, ResidualPredictor
from . import evaluate

log = logging.getLogger(__name__)

WINDOW = 15


def validation_split(train: pd.DataFrame, fraction: float = 0.25, seed: int = 0):
    """``(fit, val)``: the training trajectories split by flight (no flight in both)."""
    flights = np.array(sorted(train.flight_id.astype(str).unique()))
    rng = np.random.default_rng(seed)
    val = set(rng.permutation(flights)[:max(1, round(fraction * len(flights)))])
    is_val = train.flight_id.astype(str).isin(val)
    return train[~is_val], train[is_val]


def zero_head(model: models.Ensemble) -> models.Ensemble:
    """Output weights and bias to zero: a residual network that starts as its prior."""
    with torch.no_grad():
        model.p("fc_w").zero_()
        model.p("fc_b").zero_()
    return model


def pretrain(frame: LocalFrame, df: pd.DataFrame, cfg: BeyondConfig, seeds, horizon: int = 2):
    """A residual LSTM ensemble (one copy per seed) pretrained on every window of ``df``."""
    pts = [g[["lat", "lon", "alt", "t"]].to_numpy(float) for _, g in df.groupby("traj_id", sort=False)]
    arrays = [frame.windows(p, WINDOW, horizon) for p in pts if len(p) > WINDOW + horizon]
    model = zero_head(models.build("lstm", len(seeds), seeds=seeds, n_features=frame.n_features,
                                   window=WINDOW, horizon=horizon))
    tcfg = TrainConfig(cfg.epochs, cfg.iters_per_traj, cfg.lr, WINDOW, horizon, order="shuffled", clip=cfg.clip)
    training.pretrain(model, arrays, seeds, tcfg, progress=False)
    return model


def predictor(name: str, model, frame: LocalFrame, k: int, cfg: BeyondConfig, seeds) -> ResidualPredictor:
    online = OnlineConfig(iters=k, lr=cfg.online_lr, window=WINDOW, horizon=model.horizon, clip=cfg.clip) if k else None
    return ResidualPredictor(name, model, frame, seeds, online)


def _mean_error(pred, win) -> float:
    """Mean geodesic 3D error (m) of predictions (R, N, H, 3) on ``win``, as ``evaluate`` scores it."""
    res = pd.concat([evaluate.score(pred[r], win, "candidate", r) for r in range(len(pred))])
    return float(np.nanmean(res.j3d_geodesic_m))


def tune(train: pd.DataFrame, cfg: BeyondConfig = BeyondConfig(), formulation: str = "next", horizon: int = 2):
    """Score every candidate on the validation flights. Returns ``(choice, table)``:
    ``choice`` = dict(prior, online_iters, mixture) of the best residual candidate and of the online
    mixture over it and the motion models (``mixture``: its best settings, the experts' validation
    errors -- the prior of its weights -- and whether it beat the residual network there)."""
    fit, val = validation_split(train, cfg.val_fraction, cfg.seed)
    fw = evaluate.train_windows(fit, WINDOW, horizon)
    vw = evaluate.make_windows(val, WINDOW, horizon)
    seeds = [cfg.seed + r for r in range(cfg.repeats)]
    motion = {n: MotionPredictor.named(n, horizon).fit(fw) for n in cfg.motion}
    preds = {n: m.predict(vw, formulation) for n, m in motion.items()}
    rows = [dict(candidate=n, kind="motion", prior="", online_iters=0, val_j3d_m=_mean_error(preds[n], vw))
            for n in motion]
    learned = {}
    for prior in cfg.priors:
        frame = LocalFrame.fit(motion[prior].model, fw, formulation, cfg.n_features)
        model = pretrain(frame, fit, cfg, seeds, horizon)
        for k in cfg.online_iters:
            learned[prior, k] = predictor("candidate", model, frame, k, cfg, seeds).predict(vw, formulation)
            rows.append(dict(candidate=f"residual over {prior}, " + (f"online k={k}" if k else "frozen"),
                             kind="learned", prior=prior, online_iters=k, val_j3d_m=_mean_error(learned[prior, k], vw)))
    table = pd.DataFrame(rows)
    best = table[table.kind == "learned"].sort_values("val_j3d_m").iloc[0]
    experts = [learned[best.prior, int(best.online_iters)]] + [preds[n] for n in motion]
    val_mse = mixture.expert_mse(experts, vw)
    mixes = []
    for forget in cfg.mix_forget:
        for power in cfg.mix_power:
            mix = mixture.OnlineMixture("candidate", [], val_mse, forget, cfg.mix_pseudo, power)
            err = _mean_error(mix.combine(experts, vw), vw)
            mixes.append(dict(forget=forget, power=power, err=err))
            rows.append(dict(candidate=f"online mixture (residual + {', '.join(motion)}), forget {forget}, "
                                       f"power {power}", kind="learned", prior=best.prior,
                             online_iters=int(best.online_iters), val_j3d_m=err))
    table = pd.DataFrame(rows)
    top = min(mixes, key=lambda m: m["err"])
    mix_choice = dict(experts=["residual", *motion], forget=top["forget"], power=top["power"],
                      pseudo=cfg.mix_pseudo, val_mse=val_mse.round(3).tolist(),
                      beats_residual=bool(top["err"] < best.val_j3d_m))
    choice = dict(prior=best.prior, online_iters=int(best.online_iters), formulation=formulation,
                  val_flights=int(val.flight_id.nunique()), fit_flights=int(fit.flight_id.nunique()),
                  mixture=mix_choice)
    log.info("validation chose %s; the online mixture over it %s", best.candidate,
             "is better" if mix_choice["beats_residual"] else "is not better")
    return choice, table


def chosen(choice: dict) -> str:
    """The registry name of the learned predictor validation chose: the online mixture when it beat
    the best residual candidate there, else that candidate (``res-rlstm`` online, ``res-lstm`` frozen)."""
    if (choice.get("mixture") or {}).get("beats_residual"):
        return "mix"
    return "res-rlstm" if choice["online_iters"] else "res-lstm"


def build_mixture(residual, motion: dict, choice: dict, name: str = "mix", with_residual: bool = True):
    """The online mixture of ``choice["mixture"]`` over ``residual`` and the fitted ``motion``
    predictors ({name: predictor}); ``with_residual=False``: of the motion models alone."""
    m = choice["mixture"]
    experts = [motion[n] for n in m["experts"][1:]]
    mse = m["val_mse"] if with_residual else m["val_mse"][1:]
    return mixture.OnlineMixture(name, [residual] + experts if with_residual else experts, mse, m["forget"],
                                 m["pseudo"], m["power"])


def build(train: pd.DataFrame, choice: dict, cfg: BeyondConfig = BeyondConfig(), horizon: int = 2,
          name: str = "res-rlstm") -> ResidualPredictor:
    """The chosen candidate, rebuilt on the whole training set."""
    tw = evaluate.train_windows(train, WINDOW, horizon)
    prior = MotionPredictor.named(choice["prior"], horizon).fit(tw).model
    frame = LocalFrame.fit(prior, tw, choice["formulation"], cfg.n_features)
    seeds = [cfg.seed + r for r in range(cfg.repeats)]
    model = pretrain(frame, train, cfg, seeds, horizon)
    p = predictor(name, model, frame, choice["online_iters"], cfg, seeds)
    p.choice = choice
    return p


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
    return build_mixture(residual, motion, choice, name)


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


# -- the default model of `evaluate` -------------------------------------------------------------
DEFAULT_SOURCES = ("adsb-real", "uav-sim")


def default_dir(formulation: str = "next", cfg: BeyondConfig = BeyondConfig()) -> Path:
    """Where the default model is cached: keyed by the version, the settings and the source of the
    code that trains it, so a changed training path never reuses a stale model."""
    import hashlib

    from .. import __version__
    from ..core import paths

    here = Path(__file__).parents[1]
    code = b"".join((here / f).read_bytes() for f in (
        "studies/beyond.py", "learning/training.py", "learning/online.py", "learning/_kernels.c",
        "predictors/residual.py", "predictors/imm.py", "predictors/kinematics.py", "predictors/baselines.py"))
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
    """The default model shipped with the package for ``formulation`` (``python -m rlstm_utils.studies.beyond``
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
    with _training_lock(folder):      # two processes at first use: one trains, the other waits and loads it
        return _load_or_train_default(folder, formulation, cfg)


def ship_default(formulations=("next", "at")) -> list[Path]:
    """Train (or take from the user's cache, made by the same code) the default model of each formulation
    and copy it to :func:`shipped_dir` with ``made.json``: the cache folder's name, commit, date, machine."""
    import shutil

    from ..core import provenance

    version, out = provenance.code_version(), []        # before anything is written
    for formulation in formulations:
        folder = default_dir(formulation)
        with _training_lock(folder):
            _load_or_train_default(folder, formulation, BeyondConfig())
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
def _training_lock(folder: Path):
    """An exclusive lock (``flock``) on ``<folder>.lock`` for the ``with`` block."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    with open(folder.with_name(folder.name + ".lock"), "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        yield


def _load_or_train_default(folder: Path, formulation: str, cfg: BeyondConfig) -> ResidualPredictor:
    if (folder / "residual.json").exists() and (folder / "physics.json").exists():
        try:
            return load(folder)
        except CheckpointError as exc:
            log.warning("cached default model unusable (%s); training it again", exc)
    log.info("training the default learned predictor on the bundled data (first use; cached in %s)", folder)
    train, listed = default_training_data()
    choice, table = tune(train, cfg, formulation)
    p = build(train, choice, cfg)
    p.folder = folder
    save(p, folder, cfg, choice, listed)
    tw = evaluate.train_windows(train, WINDOW, 2)          # the motion models, fitted on the same flights
    baselines.save({n: MotionPredictor.named(n).fit(tw).model for n in baselines.PHYSICS}, folder / "physics.json", 2)
    (folder / "validation.json").write_text(json.dumps(table.to_dict(orient="records"), indent=1))
    return p


# -- chapter 6: the ablation on the test pairs ---------------------------------------------------
def ablation(train: pd.DataFrame, choice: dict, cfg: BeyondConfig, formulation: str, horizon: int = 2) -> list:
    """Every predictor of chapter 6's ablation, built on the whole training set, for one formulation:
    the motion models; the local frame with an absolute target (prior "hold") and with a residual
    target over the chosen prior; each frozen and retrained online (k of ``choice``); the online
    mixture over the chosen residual network and the motion models (``mix``), and over the motion
    models alone (``mix-motion``, to show what the network adds)."""
    tw = evaluate.train_windows(train, WINDOW, horizon)
    motion = {n: MotionPredictor.named(n, horizon).fit(tw) for n in cfg.motion}
    seeds = [cfg.seed + r for r in range(cfg.repeats)]
    k = choice["online_iters"] or max(cfg.online_iters)
    out = list(motion.values())
    from ..predictors.residual import Hold

    for target, prior in (("local", Hold(horizon=horizon)), ("res", motion[choice["prior"]].model)):
        frame = LocalFrame.fit(prior, tw, formulation, cfg.n_features)
        model = pretrain(frame, train, cfg, seeds, horizon)
        out += [predictor(f"{target}-lstm", model, frame, 0, cfg, seeds),
                predictor(f"{target}-rlstm", model, frame, k, cfg, seeds)]
    residual = out[-1] if choice["online_iters"] else out[-2]          # the candidate validation chose
    return out + [build_mixture(residual, motion, choice),
                  build_mixture(residual, motion, choice, "mix-motion", with_residual=False)]


def guard_counts(predictors) -> pd.DataFrame:
    """Plausibility-gate fallbacks and guard resets of every residual predictor after ``predict``."""
    rows = []
    for p in predictors:
        if isinstance(p, ResidualPredictor) and p.fallbacks is not None:
            rows.append(dict(model=p.name, fallbacks=int(np.sum(p.fallbacks)),
                             resets=int(sum(p.resets.values())) if p.resets else 0))
    return pd.DataFrame(rows, columns=["model", "fallbacks", "resets"])


def per_trajectory_ratio(results: pd.DataFrame, learned: str, motion) -> pd.DataFrame:
    """Per trajectory: ``learned``'s mean error over repeats against the best of ``motion`` on that
    trajectory, and whether it stays within 1.5 x + 5 m of it (the safety target)."""
    per = results.groupby(["model", "traj_id"]).j3d_geodesic_m.mean().unstack(0)
    best = per[list(motion)].min(1)
    out = pd.DataFrame({"learned_m": per[learned], "best_motion_m": best,
                        "best_motion": per[list(motion)].idxmin(1)})
    out["ratio"] = out.learned_m / out.best_motion_m
    out["within_1.5x+5m"] = out.learned_m <= 1.5 * out.best_motion_m + 5.0
    return out.sort_values("ratio", ascending=False)


NEW_MISSIONS_SEED = 4242     # not the seed of uav-sim (0) nor of any chapter's data


def new_missions(n: int = 40, seed: int = NEW_MISSIONS_SEED) -> pd.DataFrame:
    """``n`` simulated missions from a seed the ``uav-sim`` dataset never uses, cleaned as chapter 1
    cleans ``uav-sim`` (ids ``new-000`` ...): a bigger test set for ``uav-sim`` than its seven
    trajectories, never used for training or validation."""
    from ..data import cleaning, simulate

    raw = simulate.simulate(n_trajectories=n, seed=seed)
    rename = {c: raw[c].str.replace("sim-", "new-") for c in ("traj_id", "flight_id")}
    raw = raw.assign(**rename)
    clean, _ = cleaning.clean(raw, cleaning.CleaningConfig(thin_every=1))
    return clean


def with_true_targets(win, df: pd.DataFrame):
    """``win`` with its targets replaced by the ground truth (``lat_true``, ... of uav-sim)."""
    import dataclasses

    truth = df.assign(lat=df.lat_true, lon=df.lon_true, alt=df.alt_true)
    tw = evaluate.make_windows(truth, win.X.shape[1], win.Y.shape[1])
    if not (np.array_equal(tw.t, win.t) and (tw.traj_id == win.traj_id).all()):
        raise ValueError("the truth table does not match the windows row for row")
    return dataclasses.replace(win, Y=tw.Y)


def lookahead(train: pd.DataFrame, test: pd.DataFrame, choice: dict, cfg: BeyondConfig, horizon: int = 15):
    """Error against look-ahead time (s) in the ``at`` formulation, for the motion models and a
    frozen residual network over the chosen prior trained for ``horizon`` reports ahead.
    Returns the tidy results with a column ``lookahead_s``."""
    tw = evaluate.train_windows(train, WINDOW, horizon)
    motion = {n: MotionPredictor.named(n, horizon).fit(tw) for n in cfg.motion}
    frame = LocalFrame.fit(motion[choice["prior"]].model, tw, "at", cfg.n_features)
    seeds = [cfg.seed + r for r in range(cfg.repeats)]
    net = predictor("res-lstm", pretrain(frame, train, cfg, seeds, horizon), frame, 0, cfg, seeds)
    win = evaluate.make_windows(test, WINDOW, horizon)
    res = evaluate.score_predictors(list(motion.values()) + [net], win, formulation="at")
    tau = (win.T_f - win.T[:, -1:]).ravel()                 # every (predictor, repeat) block: N x H rows
    return res.assign(lookahead_s=np.tile(tau, len(res) // len(tau)))


def config_for(profile: str, repeats: int = 0) -> BeyondConfig:
    """Chapter 6's settings per profile: ``paper`` the full ones, ``quick`` seconds (tests)."""
    from ..core.errors import ConfigError

    if profile not in ("paper", "quick"):
        raise ConfigError(f"profile must be paper or quick, not {profile!r}")
    cfg = BeyondConfig() if profile == "paper" else BeyondConfig(
        motion=("cv", "kf"), priors=("kf",), epochs=1, iters_per_traj=20, repeats=2, online_iters=(0, 3))
    return cfg if not repeats else BeyondConfig(**{**cfg.to_dict(), "repeats": repeats})


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    for path in ship_default():
        log.info("wrote %s", path)
