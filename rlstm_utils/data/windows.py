"""Sliding windows: ``window`` input points followed by ``horizon`` target points.

Vocabulary used throughout: a trajectory has points 1..n (the paper counts
from 1); at time step ``t`` the points 1..t are known. A training window
starting at ``x`` uses points x..x+window-1 as input ``X`` and the next
``horizon`` points as target ``y``. With window 15 and horizon 2 the first
prediction is made at t = 17, for points 18 and 19 (paper Sec. III).
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..core.errors import DataError


def first_step(window: int = 15, horizon: int = 2) -> int:
    """The first t at which a model can be trained and predict: ``window + horizon``."""
    return window + horizon


def stream_key(traj_id) -> int:
    """A trajectory's random stream is keyed by its id, not its position in the file.

    >>> stream_key("sim-000") == stream_key("sim-000") != stream_key("sim-001")
    True
    """
    return zlib.crc32(str(traj_id).encode())


def prediction_steps(n_points: int, window: int = 15, horizon: int = 2, partial: bool = False) -> np.ndarray:
    """Every t (1-based) with t >= window + horizon whose targets t+1..t+horizon exist
    (``partial``: whose first target t+1 exists; the later ones may lie past the end).

    >>> prediction_steps(20).tolist(), prediction_steps(20, partial=True).tolist()
    ([17, 18], [17, 18, 19])
    >>> prediction_steps(18).tolist(), prediction_steps(18, partial=True).tolist()
    ([], [17])
    """
    return np.arange(first_step(window, horizon), n_points - (1 if partial else horizon) + 1)


def eval_windows(points: np.ndarray, window: int = 15, horizon: int = 2, partial: bool = False):
    """Inputs and targets for every prediction step of one trajectory.

    ``points`` (n, d). Returns ``steps`` (N,), ``X`` (N, window, d) -- points
    t-window+1..t -- and ``y`` (N, horizon, d) -- points t+1..t+horizon
    (``partial``: NaN for targets past the last point).
    """
    steps = prediction_steps(len(points), window, horizon, partial)
    idx = steps[:, None] - window + np.arange(window)          # 0-based: t-window .. t-1
    tgt = steps[:, None] + np.arange(horizon)                    # 0-based: t .. t+horizon-1
    padded = np.vstack([np.asarray(points, float), np.full((horizon, points.shape[1]), np.nan)])
    return steps, points[idx], padded[tgt]


@dataclass
class Windows:
    """All evaluation windows of a set of trajectories, in geodetic units.

    Row i is the prediction made at step ``t[i]`` of trajectory ``traj_id[i]``:
    inputs ``X[i]`` (the last ``window`` reports, times ``T[i]``), targets
    ``Y[i]`` (the next ``horizon`` reports, which arrive at times ``T_f[i]``).
    ``points[traj_id]`` keeps every trajectory's full (n, 4) lat, lon, alt, t
    for the online predictors, which also train on points 1..t.
    """

    traj_id: np.ndarray   # (N,)
    t: np.ndarray         # (N,) 1-based step: points 1..t are known
    X: np.ndarray         # (N, window, 3) lat, lon, alt of points t-window+1..t
    T: np.ndarray         # (N, window) their times, s
    Y: np.ndarray         # (N, horizon, 3) points t+1..t+horizon
    mu: np.ndarray        # (N, 3) how the networks' frame normalises this window ...
    sigma: np.ndarray     # (N, 3) ... z = (x - mu) / sigma
    T_f: np.ndarray | None = None     # (N, horizon) times of the target reports, s
    points: dict = field(default_factory=dict, repr=False)

    def __len__(self):
        return len(self.t)

    def subset(self, keep) -> Windows:
        """The rows selected by the boolean or index array ``keep``."""
        T_f = None if self.T_f is None else self.T_f[keep]
        ids = set(self.traj_id[keep])
        return Windows(self.traj_id[keep], self.t[keep], self.X[keep], self.T[keep], self.Y[keep],
                       self.mu[keep], self.sigma[keep], T_f, {k: v for k, v in self.points.items() if k in ids})


def make_windows(df: pd.DataFrame, window: int = 15, horizon: int = 2, frame=None,
                 partial: bool = False) -> Windows:
    """Evaluation windows of every trajectory in ``df`` (tidy schema), in file order.

    ``frame`` (a :mod:`~rlstm_utils.data.normalise` frame) supplies each window's
    normalisation; without one, mu = 0 and sigma = 1. ``partial`` (what
    ``evaluate`` uses) adds the last steps whose later targets lie past the
    trajectory's end: their missing targets are NaN and are not scored
    (:func:`rlstm_utils.studies.evaluate.score`), so a flight of ``window + horizon + 1``
    points (18) is scored at t = 17 for point 18. The chapters use the paper's
    protocol (``partial=False``).
    """
    parts, points = [], {}
    for tid, g in df.groupby("traj_id", sort=False):
        pts = g[["lat", "lon", "alt", "t"]].to_numpy(float)
        points[tid] = pts
        steps, X, Y = eval_windows(pts, window, horizon, partial)
        if frame is not None:
            tw = frame.windows(pts[:, :3], window, horizon)
            mu, sigma = tw.mu[steps - window], tw.sigma[steps - window]
        else:
            mu, sigma = np.zeros((len(steps), 3)), np.ones((len(steps), 3))
        parts.append((np.full(len(steps), tid, dtype=object), steps, X[..., :3], X[..., 3], Y[..., :3], mu, sigma,
                      Y[..., 3]))
    if not parts or not sum(len(p[1]) for p in parts):
        need = window + horizon + (1 if partial else horizon)
        raise DataError(f"no trajectory is long enough to evaluate (each needs at least {need} points)")
    return Windows(*(np.concatenate(p) for p in zip(*parts)), points=points)


def train_windows(df: pd.DataFrame, window: int = 15, horizon: int = 2, stride: int = 1) -> Windows:
    """Every window of the training trajectories (for tuning the motion models)."""
    w = make_windows(df, window, horizon)
    return w.subset(np.arange(len(w)) % stride == 0)
