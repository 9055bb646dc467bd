r"""Per-track predictive uncertainty: how far off *this* track's prediction may be, at each look-ahead.

One error radius for every track (:class:`.conflicts.Radius`) is as large for a UAV flying straight and
level as for one in a survey turn, so every pair of steady UAVs a kilometre apart "conflicts". Here each
track gets its own spread, from its own recent reports, and one calibration per predictor:

* **the track's scale** :math:`\sigma_i(\tau)` (:func:`track_scale`): the standard error of prediction of a
  least-squares line through the window's last reports, per axis (east and north pooled, up apart):

  .. math:: \sigma^2(\tau) = s^2 \Big(1 + \frac{1}{n} + \frac{(\tau - \bar t)^2}{\sum_k (t_k - \bar t)^2}\Big)

  with :math:`s^2` the fit's residual variance (floored at the reports' noise). A straight, steady
  track has small residuals and a small scale; a turning or climbing track, whose window a line does
  not fit, a large one;
* **a normalised conformal factor** :math:`c(\tau)` per predictor (:func:`calibrate_spread`): the
  split-conformal quantile at level :math:`\ell` of the score :math:`|e| / \sigma_i(\tau)` on calibration
  flights, so that :math:`c(\tau)\,\sigma_i(\tau)` covers the error with probability :math:`\ell`
  (marginally, for every track alike);
* **a Gaussian** with that coverage, for the conflict probability (:mod:`.probability`): per axis
  :math:`\sigma = c\,\sigma_i / \sqrt{-2 \ln(1 - \ell)}` horizontally (a 2D isotropic Gaussian puts
  :math:`\ell` inside radius :math:`\sigma \sqrt{-2 \ln(1-\ell)}`) and :math:`c\,\sigma_i / z_{(1+\ell)/2}`
  vertically.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtri

from ..predictors import kinematics
from .conflicts import Radius, calibrate_radius
from .predict import WINDOW, shown_windows, window_errors

FLOOR_H_M, FLOOR_V_M = 2.0, 1.0       # the least residual spread (GNSS noise), metres


def track_scale(X: np.ndarray, T: np.ndarray, tau_f: np.ndarray, m: int | None = None) -> tuple[np.ndarray, ...]:
    """Per-track scales (N, H) horizontal and vertical, metres, of a prediction ``tau_f`` (N, H) seconds after
    the last report of windows ``X`` (N, W, 3) lat/lon/alt at times ``T`` (N, W): the line fit's standard
    error of prediction through the last ``m`` points (all when None; at least 2)."""
    X, T, tau_f = np.asarray(X, float), np.asarray(T, float), np.asarray(tau_f, float)
    if m is not None and m < X.shape[1]:
        X, T = X[:, -m:], T[:, -m:]
    P, tau, _ = kinematics.to_local(X, T)          # ENU metres and seconds, relative to the last report
    n = tau.shape[1]
    tbar = tau.mean(1, keepdims=True)
    dt = tau - tbar
    stt = np.maximum((dt * dt).sum(1, keepdims=True), 1e-9)
    slope = (dt[..., None] * (P - P.mean(1, keepdims=True))).sum(1, keepdims=True) / stt[..., None]
    resid = P - P.mean(1, keepdims=True) - slope * dt[..., None]
    dof = max(n - 2, 1)
    s2 = (resid * resid).sum(1) / dof                # (N, 3)
    s2h = np.maximum(0.5 * (s2[:, 0] + s2[:, 1]), FLOOR_H_M ** 2)[:, None]
    s2v = np.maximum(s2[:, 2], FLOOR_V_M ** 2)[:, None]
    lever = 1.0 + 1.0 / n + (tau_f - tbar) ** 2 / stt
    return np.sqrt(s2h * lever), np.sqrt(s2v * lever)


def gaussian_factor(level: float) -> tuple[float, float]:
    """Divisors (horizontal, vertical) that turn a coverage-``level`` radius into a per-axis Gaussian sigma."""
    return math.sqrt(-2.0 * math.log1p(-level)), float(ndtri(0.5 + level / 2))   # scipy.stats.norm.ppf


@dataclass(frozen=True)
class Spread(Radius):
    """Normalised conformal factors (not metres) at ``lags`` seconds after a track's last report, held
    beyond the last; the same record and file form as :class:`.conflicts.Radius`."""

    def factor(self, lag) -> tuple[np.ndarray, np.ndarray]:
        xp = np.asarray(self.lags, float)
        return np.interp(lag, xp, self.horizontal), np.interp(lag, xp, self.vertical)

    def sigma(self, lag, scale_h, scale_v) -> tuple[np.ndarray, np.ndarray]:
        """Per-axis Gaussian sigmas (metres) at ``lag`` for tracks of scales ``scale_h``, ``scale_v``."""
        ch, cv = self.factor(lag)
        gh, gv = gaussian_factor(self.level)
        return ch * scale_h / gh, cv * scale_v / gv


def scale_of(predictor):
    """The per-track scale ``predictor``'s spread multiplies: its own (a ``scale(X, T, tau_f)`` method, as the
    look-ahead network's quantiles, :mod:`rlstm_utils.encounters.lookahead_spread`), else the line fit of the
    service's last
    :data:`.predict.WINDOW` points (:func:`track_scale`)."""
    own = getattr(predictor, "scale", None)
    return own if callable(own) else (lambda X, T, tau: track_scale(X, T, tau, m=WINDOW))


def scores_at(predictor, df, lags, window: int = WINDOW, min_points: int = 2):
    """Errors and scales (n, len(lags)) of ``predictor`` over every window the service would see on a tidy
    table, at ``lags`` seconds after each report, against the true positions where the table has them:
    ``(eh, ev, sh, sv)``; NaN where a lag is past the trajectory's end."""
    scale = scale_of(predictor)
    out = [(eh, ev, *scale(X, T, tau))
           for X, T, tau, eh, ev in window_errors(predictor, df, lags, window, min_points=min_points)]
    return tuple(np.concatenate(part) for part in zip(*out))


def calibrate_spread(predictor, df, lags, level: float = 0.9) -> Spread:
    """``predictor``'s normalised conformal factors at ``lags`` on the tidy table ``df`` (calibration flights,
    never test data): the split-conformal quantile at ``level`` of error / the track's scale."""
    eh, ev, sh, sv = scores_at(predictor, df, lags, **shown_windows(predictor))
    return Spread(lags=tuple(float(v) for v in lags), horizontal=tuple(calibrate_radius(eh / sh, level).tolist()),
                  vertical=tuple(calibrate_radius(ev / sv, level).tolist()), level=level,
                  predictor=predictor.name)


__all__ = ["FLOOR_H_M", "FLOOR_V_M", "Spread", "calibrate_spread", "gaussian_factor", "scale_of", "scores_at",
           "shown_windows", "track_scale"]
