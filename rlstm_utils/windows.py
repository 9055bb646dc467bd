"""Sliding windows: ``window`` input points followed by ``horizon`` target points.

Vocabulary used throughout: a trajectory has points 1..n (the paper counts
from 1); at time step ``t`` the points 1..t are known. A training window
starting at ``x`` uses points x..x+window-1 as input ``X`` and the next
``horizon`` points as target ``y``. With window 15 and horizon 2 the first
prediction is made at t = 17, for points 18 and 19 (paper Sec. III).
"""
from __future__ import annotations

import numpy as np


def first_step(window: int = 15, horizon: int = 2) -> int:
    """The first t at which a model can be trained and predict: ``window + horizon``."""
    return window + horizon


def prediction_steps(n_points: int, window: int = 15, horizon: int = 2) -> np.ndarray:
    """Every t (1-based) with t >= window + horizon whose targets t+1..t+horizon exist.

    >>> prediction_steps(20).tolist()
    [17, 18]
    """
    return np.arange(first_step(window, horizon), n_points - horizon + 1)


def eval_windows(points: np.ndarray, window: int = 15, horizon: int = 2):
    """Inputs and targets for every prediction step of one trajectory.

    ``points`` (n, d). Returns ``steps`` (N,), ``X`` (N, window, d) -- points
    t-window+1..t -- and ``y`` (N, horizon, d) -- points t+1..t+horizon.
    """
    steps = prediction_steps(len(points), window, horizon)
    idx = steps[:, None] - window + np.arange(window)          # 0-based: t-window .. t-1
    tgt = steps[:, None] + np.arange(horizon)                    # 0-based: t .. t+horizon-1
    return steps, points[idx], points[tgt]
