r"""Z-score normalisation, paper eqs. (13)-(15).

.. math:: Lat^* = \frac{Lat - \mu_{Lat}}{\sigma_{Lat}}

and likewise for ``lon`` and ``alt``. :math:`\sigma` is the standard deviation
(the paper says variance). The paper writes :math:`\mu, \sigma` per trajectory
:math:`U_g(i)`; computed over a whole test trajectory that would use its
future. Two causal readings are offered:

* :class:`ZScore` (``train``, the default) -- one :math:`\mu, \sigma` per
  coordinate, fitted on the **training set only**;
* :class:`HistoryZScore` (``history``) -- per trajectory, from the points
  received so far: a window whose last input point is the t-th is normalised
  with the mean and std of points 1..t (std floored at a few metres).

Both turn a trajectory into :class:`TrajectoryWindows`, the unit that
training, the online loop and evaluation consume.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

COORDS = ("lat", "lon", "alt")


@dataclass
class TrajectoryWindows:
    """Every window of one trajectory, normalised the way its frame says.

    Window k (0-based) covers points k .. k+window+horizon-1: ``Z[k, :window]``
    is the input, ``Z[k, window:]`` the targets (zero where the trajectory has
    ended). ``mu[k]``, ``sigma[k]`` undo its normalisation.
    """

    Z: np.ndarray        # (n - window + 1, window + horizon, 3) float32
    mu: np.ndarray       # (n - window + 1, 3)
    sigma: np.ndarray    # (n - window + 1, 3)
    n_points: int
    window: int = 15
    horizon: int = 2

    @property
    def n_train_windows(self) -> int:
        """Windows whose targets exist: n - window - horizon + 1."""
        return max(0, self.n_points - self.window - self.horizon + 1)

    def invert(self, z, steps) -> np.ndarray:
        """Predictions ``z`` (N, horizon, 3) made at 1-based ``steps`` back to degrees and metres."""
        k = np.asarray(steps) - self.window
        return np.asarray(z) * self.sigma[k][:, None] + self.mu[k][:, None]


def _materialise(points, window, horizon, mu, sigma) -> TrajectoryWindows:
    n = len(points)
    k = max(0, n - window + 1)
    padded = np.concatenate([np.asarray(points, float), np.zeros((horizon, 3))])
    rows = padded[np.arange(k)[:, None] + np.arange(window + horizon)]         # (k, w + h, 3)
    Z = (rows - mu[:, None]) / sigma[:, None]
    Z[:, window:][(np.arange(k)[:, None] + window + np.arange(horizon)) >= n] = 0.0
    return TrajectoryWindows(Z.astype(np.float32), mu, sigma, n, window, horizon)


def as_windows(x, window: int = 15, horizon: int = 2) -> TrajectoryWindows:
    """Already-normalised points (n, 3) -> windows with mu = 0, sigma = 1."""
    if isinstance(x, TrajectoryWindows):
        return x
    k = max(0, len(x) - window + 1)
    return _materialise(x, window, horizon, np.zeros((k, 3)), np.ones((k, 3)))


@dataclass(frozen=True)
class ZScore:
    mean: tuple
    std: tuple
    columns: tuple = COORDS
    kind = "train"

    @classmethod
    def fit(cls, df: pd.DataFrame, columns=COORDS) -> ZScore:
        """Fit per-column mean and (population) standard deviation.

        >>> s = ZScore.fit(pd.DataFrame(dict(lat=[1., 3.], lon=[0., 0.], alt=[10., 30.])))
        >>> s.mean, s.std
        ((2.0, 0.0, 20.0), (1.0, 1.0, 10.0))
        """
        x = df[list(columns)].to_numpy(float)
        std = x.std(axis=0)
        std[std == 0] = 1.0  # a constant column stays centred, not divided by zero
        return cls(tuple(map(float, x.mean(axis=0))), tuple(map(float, std)), tuple(columns))

    def transform(self, x):
        """(..., 3) array of lat, lon, alt -> normalised."""
        return (np.asarray(x, float) - np.asarray(self.mean)) / np.asarray(self.std)

    def inverse(self, z):
        """Exact inverse of :meth:`transform`."""
        return np.asarray(z, float) * np.asarray(self.std) + np.asarray(self.mean)

    def windows(self, points, window: int = 15, horizon: int = 2) -> TrajectoryWindows:
        k = max(0, len(points) - window + 1)
        return _materialise(points, window, horizon, np.tile(self.mean, (k, 1)), np.tile(self.std, (k, 1)))

    def save(self, path: Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=1))

    @classmethod
    def load(cls, path: Path) -> ZScore:
        return load(path)

    def to_dict(self):
        return dict(kind=self.kind, mean=self.mean, std=self.std, columns=self.columns)


@dataclass(frozen=True)
class HistoryZScore:
    """Per-trajectory Z-scores from each trajectory's own past (no future, no other flights).

    ``floor_m`` / ``floor_alt_m``: smallest std used (metres), so that a UAV
    that has hovered so far does not divide by its GNSS noise. ``reference``
    (the training-set :class:`ZScore`) is kept for the record only.

    >>> f = HistoryZScore()
    >>> w = f.windows(np.c_[36 + np.arange(20) * 1e-4, np.full(20, 120.0), np.full(20, 50.0)])
    >>> w.Z.shape, round(float(w.mu[0, 0]), 4)
    ((6, 17, 3), 36.0007)
    """

    floor_m: float = 5.0
    floor_alt_m: float = 2.0
    reference: dict = field(default_factory=dict)
    kind = "history"

    def windows(self, points, window: int = 15, horizon: int = 2) -> TrajectoryWindows:
        x = np.asarray(points, float)
        n = np.arange(1, len(x) + 1)[:, None]
        mean = np.cumsum(x, 0) / n
        var = np.maximum(np.cumsum(x ** 2, 0) / n - mean ** 2, 0.0)
        lat = np.radians(x[0, 0] if len(x) else 0.0)        # the first report: nothing from the future
        floor = np.array([self.floor_m / 111_132.0, self.floor_m / (111_320.0 * np.cos(lat)), self.floor_alt_m])
        std = np.maximum(np.sqrt(var), floor)
        last = np.arange(max(0, len(x) - window + 1)) + window - 1                 # a window's last input
        return _materialise(x, window, horizon, mean[last], std[last])

    def save(self, path: Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=1))

    def to_dict(self):
        return dict(kind=self.kind, floor_m=self.floor_m, floor_alt_m=self.floor_alt_m, reference=self.reference)


FRAMES = {"train": ZScore, "history": HistoryZScore}


def from_dict(d: dict):
    """A frame from its saved form (``kind`` defaults to ``train``)."""
    if d.get("kind", "train") == "history":
        return HistoryZScore(d.get("floor_m", 5.0), d.get("floor_alt_m", 2.0), d.get("reference", {}))
    return ZScore(tuple(d["mean"]), tuple(d["std"]), tuple(d.get("columns", COORDS)))


def load(path):
    """Load ``scaler.json``: a :class:`ZScore` or a :class:`HistoryZScore`."""
    return from_dict(json.loads(Path(path).read_text()))
