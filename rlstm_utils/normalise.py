r"""Z-score normalisation, paper eqs. (13)-(15).

.. math:: Lat^* = \frac{Lat - \mu_{Lat}}{\sigma_{Lat}}

and likewise for ``lon`` and ``alt``. The paper writes :math:`\mu, \sigma` per
trajectory; computed on a test trajectory that would use its future, so the
statistics here are fitted on the **training set only** and reused unchanged
for every test trajectory. :math:`\sigma` is the standard deviation (the paper
says variance).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

COORDS = ("lat", "lon", "alt")


@dataclass(frozen=True)
class ZScore:
    mean: tuple
    std: tuple
    columns: tuple = COORDS

    @classmethod
    def fit(cls, df: pd.DataFrame, columns=COORDS) -> "ZScore":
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

    def save(self, path: Path) -> None:
        Path(path).write_text(json.dumps(dict(mean=self.mean, std=self.std,
                                              columns=self.columns), indent=1))

    @classmethod
    def load(cls, path: Path) -> "ZScore":
        d = json.loads(Path(path).read_text())
        return cls(tuple(d["mean"]), tuple(d["std"]), tuple(d["columns"]))

    def to_dict(self):
        return dict(mean=self.mean, std=self.std, columns=self.columns)
