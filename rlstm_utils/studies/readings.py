"""Reading ablations: the places where the paper's text admits more than one reading, run side by side.

Could the paper's 6.25 m (RLSTM) and 14.96 m (RNN) come from how it normalised, how it
pretrained, its window, or RLSTM's carry-over? Each :class:`Reading` is one answer, labelled with
the sentence of the paper it reads; :func:`run` pretrains the LSTM and the RNN under it, runs RLSTM
on the paper's test trajectories T1..T7, and scores all three on the same (trajectory, t) pairs.

========================== ============================================================ ==========
reading                    what changes                                                 future?
========================== ============================================================ ==========
``baseline``               training-set mu, sigma; k iterations per trajectory in        no
                           blocks; window 15; RLSTM carries its weights (chapters 2-4)
``norm-history``           per trajectory, mu, sigma of points 1..t (chapter 2's         no
                           ``history``)
``norm-whole``             per trajectory, mu, sigma of the *whole* trajectory, eqs.     **yes**
                           13-15 as printed (:class:`WholeTrajectoryZScore`)
``norm-region``            training-set mu, sigma of the region the trajectory starts    no
                           in (:class:`RegionZScore`)
``pretrain-shuffled``      the same e x n_train x k windows, shuffled across T           no
``pretrain-literal``       Alg. 1 lines 1-7 to the letter: e x k iterations in all,      no
                           each on a window drawn from anywhere in T
``window-16``              16 input points ("the xth to (x+15)th"); first step t = 18    no
``rlstm-reset``            RLSTM restarts from the pretrained weights at every step      no
========================== ============================================================ ==========

Every reading trains ``repeats`` copies (seeds ``seed .. seed + repeats - 1``) in lockstep;
readings that share a frame and a pretraining share the pretrained networks. A window-16
reading predicts from t = 18 on, so :func:`summary` compares every reading on the pairs they
all have (t >= 18 when ``window-16`` is among them).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..core.config import OnlineConfig, TrainConfig
from ..data.normalise import COORDS, HistoryZScore, TrajectoryWindows, ZScore, _materialise
from ..learning import models, training
from ..predictors import FrozenNetwork
from ..predictors.networks import OnlineRLSTM
from . import evaluate, metrics

KM_PER_DEG = 111.1


@dataclass(frozen=True)
class WholeTrajectoryZScore:
    """Eqs. 13-15 as printed: mu, sigma of trajectory U_g(i) over **all** its points.

    On a test trajectory this **uses the future**: the window at step t is normalised with
    statistics of points that arrive after t. Offered only to measure what the leak is worth.
    ``floor_m`` / ``floor_alt_m`` as in :class:`~rlstm_utils.data.normalise.HistoryZScore`.
    """

    floor_m: float = 5.0
    floor_alt_m: float = 2.0
    kind = "whole"
    uses_future = True

    def windows(self, points, window: int = 15, horizon: int = 2) -> TrajectoryWindows:
        x = np.asarray(points, float)
        lat = np.radians(x[0, 0] if len(x) else 0.0)
        floor = np.array([self.floor_m / 111_132.0, self.floor_m / (111_320.0 * np.cos(lat)), self.floor_alt_m])
        mu, sd = x.mean(0), np.maximum(x.std(0), floor)
        k = max(0, len(x) - window + 1)
        return _materialise(x, window, horizon, np.tile(mu, (k, 1)), np.tile(sd, (k, 1)))


@dataclass(frozen=True)
class RegionZScore:
    """Training-set mu, sigma per region: a trajectory is normalised with the statistics of the
    training trajectories of the region its **first report** lies in (nothing from its future).

    Regions: training trajectories whose first reports lie within ``radius_km`` of a region's
    first member (greedy, in file order). Fit with :meth:`fit`.
    """

    centres: tuple            # ((lat, lon), ...) of each region's first trajectory start
    scalers: tuple            # ZScore per region
    counts: tuple = ()        # training trajectories per region
    kind = "region"
    uses_future = False

    @classmethod
    def fit(cls, train: pd.DataFrame, radius_km: float = 150.0) -> RegionZScore:
        starts = train.groupby("traj_id", sort=False)[["lat", "lon"]].first()
        centres, members = [], []
        for tid, (lat, lon) in starts.iterrows():
            d = [_km(lat, lon, c) for c in centres]
            if d and min(d) <= radius_km:
                members[int(np.argmin(d))].append(tid)
            else:
                centres.append((float(lat), float(lon)))
                members.append([tid])
        scalers = tuple(ZScore.fit(train[train.traj_id.isin(m)]) for m in members)
        return cls(tuple(centres), scalers, tuple(len(m) for m in members))

    def region(self, points) -> int:
        lat, lon = np.asarray(points, float)[0, :2]
        return int(np.argmin([_km(lat, lon, c) for c in self.centres]))

    def windows(self, points, window: int = 15, horizon: int = 2) -> TrajectoryWindows:
        return self.scalers[self.region(points)].windows(points, window, horizon)


def _km(lat, lon, c) -> float:
    return float(np.hypot(lat - c[0], (lon - c[1]) * np.cos(np.radians(lat)))) * KM_PER_DEG


@dataclass(frozen=True)
class Reading:
    """One reading of the paper: the sentence it reads and the settings that follow from it."""

    name: str
    group: str                 # normalisation, pretraining, window, online
    sentence: str              # the paper's words it reads
    frame: str = "train"       # train, history, whole, region
    order: str = "blocks"      # blocks, shuffled, literal
    window: int = 15
    carry: bool = True

    @property
    def uses_future(self) -> bool:
        return self.frame == "whole"

    @property
    def label(self) -> str:
        return self.name + (" (uses the future)" if self.uses_future else "")


READINGS = (
    Reading("baseline", "baseline", "chapters 2-4: mu, sigma of the training set; Alg. 1 with k iterations per "
            "trajectory per epoch; 15 input points; weights carried from step to step"),
    Reading("norm-history", "normalisation", "eqs. 13-15, mu_Lat_g(i): per trajectory, from the points received "
            "so far", frame="history"),
    Reading("norm-whole", "normalisation", "eqs. 13-15 as printed: per trajectory U_g(i), over all its points",
            frame="whole"),
    Reading("norm-region", "normalisation", "'normalise the data' with the statistics of the airspace the UAV "
            "flies in (per-region training sets)", frame="region"),
    Reading("pretrain-shuffled", "pretraining", "Alg. 1 lines 2-7, 'train the LSTM on T': the same windows, "
            "shuffled across all of T", order="shuffled"),
    Reading("pretrain-literal", "pretraining", "Alg. 1 lines 1-7 to the letter: for i = 1..e, for j = 1..k, "
            "train on T (e x k iterations in all)", order="literal"),
    Reading("window-16", "window", "'the xth to (x+15)th trajectory points' (16 inputs) and 'predict from the "
            "2nd to 17th'", window=16),
    Reading("rlstm-reset", "online", "Alg. 1 line 11 read as 'train the pretrained LSTM on points 1..t' afresh at "
            "every t", carry=False),
)
BY_NAME = {r.name: r for r in READINGS}


def make_frame(kind: str, train: pd.DataFrame):
    """The normalisation frame of a reading, fitted on ``train`` (tidy schema) where it needs fitting."""
    if kind == "train":
        return ZScore.fit(train)
    if kind == "history":
        return HistoryZScore(reference=ZScore.fit(train).to_dict())
    if kind == "whole":
        return WholeTrajectoryZScore()
    if kind == "region":
        return RegionZScore.fit(train)
    raise ValueError(f"unknown frame {kind!r}; choose from train, history, whole, region")


def merged(trajectories) -> TrajectoryWindows:
    """All training windows of ``trajectories`` as one pseudo-trajectory, so that a pretraining
    "trajectory block" of k iterations draws each window uniformly from anywhere in T."""
    Z = np.concatenate([w.Z[:w.n_train_windows] for w in trajectories])
    w0 = trajectories[0]
    n = len(Z) + w0.window + w0.horizon - 1                 # n_train_windows == len(Z)
    return TrajectoryWindows(Z, np.zeros((len(Z), 3)), np.ones((len(Z), 3)), n, w0.window, w0.horizon)


def pretrain(arch: str, trajectories, seeds, cfg: TrainConfig, order: str = "blocks") -> models.Ensemble:
    """Pretrain ``arch`` under a pretraining reading: ``blocks`` / ``shuffled`` are
    :func:`rlstm_utils.learning.training.pretrain` with that ``order``; ``literal`` is e x k iterations in
    all, each on a window drawn from anywhere in T."""
    model = models.build(arch, n_copies=len(seeds), seeds=seeds, window=cfg.window, horizon=cfg.horizon)
    if order == "literal":
        training.pretrain(model, [merged(trajectories)], seeds, cfg, progress=False)
    else:
        cfg = TrainConfig(**{**cfg.to_dict(), "order": order})
        training.pretrain(model, trajectories, seeds, cfg, progress=False)
    return model


@dataclass
class Outcome:
    """What :func:`run` returns: the tidy ``results`` (column ``reading``), seconds per reading."""

    results: pd.DataFrame
    seconds: dict = field(default_factory=dict)
    frames: dict = field(default_factory=dict)


def run(train: pd.DataFrame, test: pd.DataFrame, names: dict, train_cfg: TrainConfig, online_cfg: OnlineConfig,
        repeats: int = 3, seed: int = 0, readings=READINGS, dataset: str = "", pretrained: dict | None = None,
        rlstm=None, baseline_rlstm: pd.DataFrame | None = None) -> Outcome:
    """Every reading on the test trajectories in ``test`` (tidy schema; the paper's T1..T7).

    ``train_cfg`` / ``online_cfg``: the profile's protocol (e, k, lr); a reading changes only what it
    names. ``pretrained``: optional {"lstm": Ensemble, "rnn": Ensemble} already trained the baseline
    way (training-set frame, blocks, window 15) with seeds ``seed..`` -- chapter 3's checkpoints, whose
    first ``repeats`` copies are exactly what this would train (copies are independent) -- to save
    the baseline's pretraining. ``rlstm``: names of the readings whose RLSTM is run (``None``: all;
    RLSTM's online loop is what costs, ~0.06 ms per copy-iteration); ``baseline_rlstm``: chapter 4's
    RLSTM results on these trajectories, whose repeats ``< repeats`` then stand for the baseline's
    RLSTM (same protocol and seeds, other random streams for the windows). ``rlstm-reset`` changes
    RLSTM only: its frozen networks are the baseline's and are not scored twice. Returns an
    :class:`Outcome`; ``results`` has the columns of :func:`rlstm_utils.studies.evaluate.score` plus
    ``reading``, models ``rnn``, ``lstm`` and ``rlstm``.
    """
    seeds = [seed + r for r in range(repeats)]
    cache, frames, parts, seconds = {}, {}, [], {}
    groups = dict(tuple(train.groupby("traj_id", sort=False)))
    for rd in readings:
        tic = time.perf_counter()
        if rd.frame not in frames:
            frames[rd.frame] = make_frame(rd.frame, train)
        frame = frames[rd.frame]
        tcfg = TrainConfig(**{**train_cfg.to_dict(), "window": rd.window})
        key = (rd.frame, rd.order, rd.window)
        if key not in cache:
            if key == ("train", "blocks", train_cfg.window) and pretrained:
                cache[key] = {a: m.select(list(range(repeats))) for a, m in pretrained.items()}
            else:
                arrays = [frame.windows(g[list(COORDS)].to_numpy(), rd.window, tcfg.horizon)
                          for g in groups.values()]
                cache[key] = {a: pretrain(a, arrays, seeds, tcfg, rd.order) for a in ("lstm", "rnn")}
        nets = cache[key]
        ocfg = OnlineConfig(**{**online_cfg.to_dict(), "window": rd.window, "carry": rd.carry})
        win = evaluate.make_windows(test, rd.window, tcfg.horizon, frame)
        predictors = [] if not rd.carry else [FrozenNetwork(nets["rnn"], "rnn"), FrozenNetwork(nets["lstm"], "lstm")]
        reuse = rd.name == "baseline" and baseline_rlstm is not None
        if (rlstm is None or rd.name in rlstm) and not reuse:
            predictors.append(OnlineRLSTM(nets["lstm"], seeds, ocfg, frame, progress=False))
        if predictors:
            parts.append(evaluate.score_predictors(predictors, win, dataset, names).assign(reading=rd.name))
        if reuse:
            b = baseline_rlstm[(baseline_rlstm.model == "rlstm") & (baseline_rlstm.repeat < repeats)
                               & baseline_rlstm.traj_id.isin(set(win.traj_id))]
            parts.append(b.assign(reading=rd.name))
        seconds[rd.name] = round(time.perf_counter() - tic, 2)
    return Outcome(pd.concat(parts, ignore_index=True), seconds, frames)


def common_pairs(results: pd.DataFrame) -> pd.DataFrame:
    """The rows whose (traj_id, t, step) every reading scored (a window-16 reading starts at t = 18)."""
    keys = ["traj_id", "t", "step"]
    n = results.reading.nunique()
    have = results[keys + ["reading"]].drop_duplicates().groupby(keys).reading.nunique()
    keep = have[have == n].index
    return results.set_index(keys).loc[lambda d: d.index.isin(keep)].reset_index()


def summary(results: pd.DataFrame, paper: dict | None = None) -> pd.DataFrame:
    """One row per (reading, model): mean 3D error over repeats, 95 % CI, invalid predictions, on the
    pairs every reading has; ``paper``: {model: metres} adds the paper's number and whether the mean
    comes within a factor of 2 of it (``near_paper``)."""
    from .paper import REPORTED

    paper = REPORTED if paper is None else paper
    common = common_pairs(results)
    s = metrics.repeat_summary(common, by=("reading", "model"))
    order = {r.name: k for k, r in enumerate(READINGS)}
    s = s.assign(_o=s.reading.map(order).fillna(99), future=s.reading.map(
        lambda n: BY_NAME[n].uses_future if n in BY_NAME else False))
    s["paper_m"] = s.model.map(paper)
    s["near_paper"] = s["mean"] <= 2 * s.paper_m          # within a factor of 2 of the paper's number (or better)
    s.loc[s.paper_m.isna(), "near_paper"] = False
    cols = ["reading", "model", "mean", "std", "ci_low", "ci_high", "repeats", "invalid", "future", "paper_m",
            "near_paper"]
    return s.sort_values(["_o", "model"])[cols].reset_index(drop=True)


def wide(s: pd.DataFrame) -> pd.DataFrame:
    """:func:`summary` as one row per reading: "mean (CI low–high)" per model, in metres."""
    cell = s.assign(v=[f"{m:,.1f} ({lo:,.1f}–{hi:,.1f})" for m, lo, hi in zip(s["mean"], s.ci_low, s.ci_high)])
    t = cell.pivot(index="reading", columns="model", values="v")
    t = t.loc[list(dict.fromkeys(s.reading)), [m for m in ("rlstm", "lstm", "rnn") if m in t.columns]]
    t.index = [BY_NAME[n].label if n in BY_NAME else n for n in t.index]
    return t


def last_trajectory(n_windows, seed: int, cfg: TrainConfig) -> int:
    """Index of the training trajectory whose block of k iterations comes last in pretraining copy ``seed``
    (blocks order): the trajectory that copy saw last, which pulls its frozen weights."""
    ids = training.schedule(n_windows, seed, TrainConfig(**{**cfg.to_dict(), "order": "blocks"}))
    offsets = np.concatenate([[0], np.cumsum(n_windows)])
    return int(np.searchsorted(offsets, ids[-1], side="right") - 1)


def parse(names: str) -> tuple:
    """``"all"``, ``"none"`` / ``""`` or comma-separated reading names -> the :class:`Reading` tuple
    (always with ``baseline`` first when any is chosen).

    >>> [r.name for r in parse("window-16")]
    ['baseline', 'window-16']
    """
    from ..core.errors import ConfigError

    names = (names or "").strip()
    if names in ("", "none"):
        return ()
    if names == "all":
        return READINGS
    chosen = [n.strip() for n in names.split(",") if n.strip()]
    unknown = [n for n in chosen if n not in BY_NAME]
    if unknown:
        raise ConfigError(f"unknown reading(s) {unknown}; choose from {[r.name for r in READINGS]}, 'all' or 'none'")
    return tuple(r for r in READINGS if r.name == "baseline" or r.name in chosen)
