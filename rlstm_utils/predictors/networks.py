"""The paper's networks behind the :class:`~.base.Predictor` interface.

* :class:`FrozenNetwork` -- a pretrained ensemble, one copy per repeat, weights fixed;
* :class:`OnlineRLSTM` -- RLSTM: each copy retrains on each trajectory as its points
  arrive (:func:`rlstm_utils.learning.online.run`, lockstep over repeats x trajectories).

The networks do not take report times as input, so both formulations give
them the same information: their predictions are the same in each.
"""
from __future__ import annotations

import numpy as np

from ..core.config import OnlineConfig
from ..data.normalise import COORDS
from ..data.windows import Windows, stream_key
from ..learning import models, online
from .base import check_formulation


class FrozenNetwork:
    """A pretrained :class:`~rlstm_utils.learning.models.Ensemble`; copy r is repeat r."""

    def __init__(self, model: models.Ensemble, name: str | None = None):
        self.model = model
        self.name = name or model.arch

    def fit(self, train: Windows) -> FrozenNetwork:
        return self        # pretrained by rlstm_utils.learning.training (chapter 3)

    def predict(self, win: Windows, formulation: str = "next") -> np.ndarray:
        check_formulation(formulation)
        z = ((win.X - win.mu[:, None]) / win.sigma[:, None]).astype(np.float32)
        return models.predict(self.model, z) * win.sigma[:, None] + win.mu[:, None]


class OnlineRLSTM:
    """RLSTM (Alg. 1, lines 8-17) from a pretrained LSTM; ``frame`` normalises like its training."""

    name = "rlstm"

    def __init__(self, pretrained: models.Ensemble, seeds, cfg: OnlineConfig, frame, progress: bool = True):
        self.pretrained, self.seeds, self.cfg, self.frame = pretrained, list(seeds), cfg, frame
        self.progress = progress
        self.last_run: online.OnlineResult | None = None

    def fit(self, train: Windows) -> OnlineRLSTM:
        return self        # it learns online, on each test trajectory

    def predict(self, win: Windows, formulation: str = "next") -> np.ndarray:
        check_formulation(formulation)
        ids = list(dict.fromkeys(win.traj_id))
        arrays = [self.frame.windows(win.points[i][:, :len(COORDS)], self.cfg.window, self.cfg.horizon)
                  for i in ids]
        # random streams keyed by the trajectory's id (not its position): row order never matters;
        # partial windows (evaluate) ask for the last steps whose later targets lie past the end
        partial = bool(np.isnan(win.Y).any())
        res = online.run(self.pretrained, arrays, self.seeds[:self.pretrained.n_copies], self.cfg,
                         progress=self.progress, traj_keys=[stream_key(i) for i in ids], partial=partial)
        self.last_run = res
        out = np.full((self.pretrained.n_copies, len(win), self.cfg.horizon, 3), np.nan)
        index = {(tid, t): i for i, (tid, t) in enumerate(zip(win.traj_id, win.t))}
        for (r, j), p in res.predictions.items():
            pairs = [(k, index.get((ids[j], int(t)))) for k, t in enumerate(res.steps[:len(p)])]
            pairs = [(k, i) for k, i in pairs if i is not None]
            ks, rows = [k for k, _ in pairs], [i for _, i in pairs]
            out[r, rows] = p[ks] * win.sigma[rows][:, None] + win.mu[rows][:, None]
        return out
