"""The evaluation protocol: every predictor, the same (trajectory, t) pairs.

On every test trajectory, at every t from ``window + horizon`` (17) on with
t+1 .. t+horizon known, each predictor predicts t+1 and t+2 from points up
to t (networks and motion models see the last ``window`` of them; RLSTM has
also trained on all of them). :func:`score` turns predictions into the tidy
results table, one row per (dataset, model, repeat, traj_id, t, step).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from . import metrics, models
from .normalise import COORDS
from .windows import eval_windows


@dataclass
class Windows:
    """All evaluation windows of a set of trajectories, in geodetic units."""

    traj_id: np.ndarray   # (N,)
    t: np.ndarray         # (N,) 1-based step: points 1..t are known
    X: np.ndarray         # (N, window, 3) lat, lon, alt of points t-window+1..t
    T: np.ndarray         # (N, window) their times, s
    Y: np.ndarray         # (N, horizon, 3) points t+1..t+horizon
    mu: np.ndarray        # (N, 3) how the networks' frame normalises this window ...
    sigma: np.ndarray     # (N, 3) ... z = (x - mu) / sigma

    def __len__(self):
        return len(self.t)


def make_windows(df: pd.DataFrame, window: int = 15, horizon: int = 2, frame=None) -> Windows:
    """Evaluation windows of every trajectory in ``df`` (tidy schema), in file order.

    ``frame`` (a :mod:`~rlstm_utils.normalise` frame) supplies each window's
    normalisation; without one, mu = 0 and sigma = 1.
    """
    parts = []
    for tid, g in df.groupby("traj_id", sort=False):
        pts = g[list(COORDS) + ["t"]].to_numpy(float)
        steps, X, Y = eval_windows(pts, window, horizon)
        if frame is not None:
            tw = frame.windows(pts[:, :3], window, horizon)
            mu, sigma = tw.mu[steps - window], tw.sigma[steps - window]
        else:
            mu, sigma = np.zeros((len(steps), 3)), np.ones((len(steps), 3))
        parts.append((np.full(len(steps), tid, dtype=object), steps, X[..., :3], X[..., 3], Y[..., :3], mu, sigma))
    if not parts:
        raise ValueError("no trajectory is long enough to evaluate")
    return Windows(*(np.concatenate(p) for p in zip(*parts)))


def train_windows(df: pd.DataFrame, window: int = 15, horizon: int = 2, stride: int = 1) -> Windows:
    """Every window of the training trajectories (for tuning the motion models)."""
    w = make_windows(df, window, horizon)
    keep = np.arange(len(w)) % stride == 0
    return Windows(w.traj_id[keep], w.t[keep], w.X[keep], w.T[keep], w.Y[keep], w.mu[keep], w.sigma[keep])


def network_predictions(model: models.Ensemble, win: Windows) -> np.ndarray:
    """Geodetic predictions (E, N, horizon, 3) of every copy of a frozen model."""
    z = ((win.X - win.mu[:, None]) / win.sigma[:, None]).astype(np.float32)
    return models.predict(model, z) * win.sigma[:, None] + win.mu[:, None]


def score(pred: np.ndarray, win: Windows, model: str, repeat: int, dataset: str = "") -> pd.DataFrame:
    """Tidy results of one predictor and repeat: ``pred`` (N, horizon, 3) geodetic."""
    N, H = pred.shape[:2]
    err = metrics.point_errors(pred, win.Y)
    out = pd.DataFrame({
        "dataset": dataset, "model": model, "repeat": repeat,
        "traj_id": np.repeat(win.traj_id, H), "t": np.repeat(win.t, H),
        "step": np.tile(np.arange(1, H + 1), N),
        **{f"{c}_hat": pred[..., k].ravel() for k, c in enumerate(COORDS)},
        **{c: win.Y[..., k].ravel() for k, c in enumerate(COORDS)},
        **{k: v.ravel() for k, v in err.items()},
    })
    return out


def online_predictions(result, trajectories_ids, win: Windows):
    """Map :class:`rlstm_utils.online.OnlineResult` onto the evaluation windows.

    ``win`` must come from the same frame as the online run's windows.
    Returns {repeat: (N, horizon, 3) geodetic} aligned with ``win``.
    """
    index = {(tid, t): i for i, (tid, t) in enumerate(zip(win.traj_id, win.t))}
    out = {}
    for (r, j), p in result.predictions.items():
        tid = trajectories_ids[j]
        rows = [index[(tid, int(t))] for t in result.steps[:len(p)]]
        out.setdefault(r, np.full((len(win), p.shape[1], 3), np.nan))[rows] = (
            p * win.sigma[rows][:, None] + win.mu[rows][:, None])
    return out


def check_same_pairs(results: pd.DataFrame) -> None:
    """Raise unless every (model, repeat) was scored on the same (traj_id, t, step) set."""
    keys = results.groupby(["model", "repeat"])[["traj_id", "t", "step"]].apply(
        lambda g: hash(tuple(sorted(map(tuple, g.to_numpy())))))
    if keys.nunique() > 1:
        raise AssertionError(f"predictors were scored on different pairs: {keys.to_dict()}")


def frozen_results(networks: dict, physics: dict, win: Windows, dataset: str = "",
                   names: dict | None = None) -> pd.DataFrame:
    """Score frozen networks (every copy is a repeat) and motion models on ``win``.

    ``networks``: {arch: Ensemble}; ``physics``: {name: fitted MotionModel};
    ``names``: {traj_id: "T1", ...} marks the paper's test trajectories.
    """
    parts = []
    for arch, model in networks.items():
        pred = network_predictions(model, win)
        parts += [score(pred[r], win, arch, r, dataset) for r in range(model.n_copies)]
    for name, mm in physics.items():
        parts.append(score(mm.predict(win.X, win.T), win, name, 0, dataset))
    return add_test_names(pd.concat(parts, ignore_index=True), names)


def add_test_names(results: pd.DataFrame, names: dict | None) -> pd.DataFrame:
    """Column ``test_name``: T1..T7 for the paper's test trajectories, "" otherwise."""
    names = names or {}
    return results.assign(test_name=results.traj_id.map(names).fillna(""))
