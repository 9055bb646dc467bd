"""Beyond the paper (chapter 6): build the residual predictor and choose its settings on validation
flights only (the default model that ``evaluate`` and ``follow --learned mix`` use is trained by this
protocol: :mod:`.default_model`).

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

import logging

import numpy as np
import pandas as pd
import torch

from ..core.config import BeyondConfig, OnlineConfig, TrainConfig
from ..learning import models, training
from ..predictors import MotionPredictor, mixture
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

