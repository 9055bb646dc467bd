"""Motion models (:mod:`rlstm_utils.predictors.baselines`) behind the :class:`~.base.Predictor` interface."""
from __future__ import annotations

import numpy as np

from ..data.windows import Windows
from . import baselines, kinematics
from .base import future_times


class MotionPredictor:
    """A :class:`~rlstm_utils.predictors.kinematics.MotionModel` as a predictor (one "repeat": it is deterministic)."""

    def __init__(self, model: kinematics.MotionModel):
        self.model = model
        self.name = model.name
        self._last = (None, None, None)     # (windows, formulation, prediction): an online mixture reuses it

    @classmethod
    def named(cls, name: str, horizon: int = 2, **params) -> MotionPredictor:
        return cls(baselines.PHYSICS[name](horizon=horizon, **params))

    def fit(self, train: Windows) -> MotionPredictor:
        self.model.fit(train.X, train.T, train.Y)
        self._last = (None, None, None)
        return self

    def predict(self, win: Windows, formulation: str = "next") -> np.ndarray:
        if self._last[0] is win and self._last[1] == formulation:
            return self._last[2]
        if formulation == "next":   # the model's own rule: the window's mean interval (bit for bit as before)
            out = self.model.predict(win.X, win.T)[None]
        else:
            P, tau, ref = kinematics.to_local(np.asarray(win.X, float), np.asarray(win.T, float))
            out = kinematics.to_geodetic(self.model._predict_local(P, tau, future_times(win, formulation)), ref)[None]
        out.flags.writeable = False           # shared with whoever asks again for the same windows
        self._last = (win, formulation, out)
        return out
