"""The predictor interface that ``evaluate``, the chapters and the surveillance service share.

A predictor sees a :class:`~rlstm_utils.data.windows.Windows` -- the last
``window`` reports of every (trajectory, t) pair -- and returns geodetic
predictions of the next ``horizon`` reports, one set per repeat::

    predictor.fit(train_windows)             # motion models: grid search; networks: no-op
    y_hat = predictor.predict(win)           # (R, N, horizon, 3) lat, lon, alt

``formulation`` says what the predictor is told about the future:

* ``"next"`` -- the paper's: the next reports, their times unknown (a motion
  model assumes the window's mean interval);
* ``"at"`` -- the positions at the given times ``win.T_f`` of those reports,
  as a surveillance centre asking "where will it be at tau" would.

Every predictor gets exactly the same information in each formulation.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ..core.errors import ConfigError
from ..data.windows import Windows

FORMULATIONS = ("next", "at")


def check_formulation(formulation: str) -> str:
    if formulation not in FORMULATIONS:
        raise ConfigError(f"formulation must be one of {FORMULATIONS}, not {formulation!r}")
    return formulation


def future_times(win: Windows, formulation: str) -> np.ndarray:
    """Seconds after each window's last report at which to predict, (N, horizon).

    ``next``: h times the window's mean interval; ``at``: the real report times.
    """
    tau_last = win.T[:, -1:]
    if check_formulation(formulation) == "at":
        if win.T_f is None:
            raise ConfigError("formulation 'at' needs the target times (Windows.T_f)")
        return win.T_f - tau_last
    H = win.Y.shape[1]
    mean_dt = (win.T[:, -1] - win.T[:, 0]) / (win.T.shape[1] - 1)
    return mean_dt[:, None] * np.arange(1, H + 1)


@runtime_checkable
class Predictor(Protocol):
    """What every predictor offers; see the module docstring."""

    name: str

    def fit(self, train: Windows) -> Predictor:
        """Choose settings on training windows only; returns ``self``."""

    def predict(self, win: Windows, formulation: str = "next") -> np.ndarray:
        """Geodetic predictions (R, N, horizon, 3), one set per repeat."""
