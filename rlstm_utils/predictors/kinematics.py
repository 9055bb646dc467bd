r"""Motion-model predictors: what surveillance trackers in service use.

Each reads the same last ``window`` reports as the networks, but not the same
inputs: the paper's networks get the positions only (lat, lon, alt), while the
motion models also use the **report times** (to estimate velocities in m/s and
place the next reports) -- information the networks do not have (chapter 6
gives it to a network too). Each predicts the next ``horizon`` reports.
The time of a future report is not known in advance; every motion model
assumes the next reports come at the window's mean interval
:math:`\bar{\Delta}`, i.e. at :math:`\tau_h = h \bar{\Delta}` after the last.
Positions are handled in the local East-North-Up frame of the last report.

* ``cv``  -- constant velocity: least-squares line through the last ``m`` points;
* ``ca``  -- constant acceleration: least-squares parabola through the last ``m``;
* ``kf``  -- Kalman filter with a constant-velocity model (white-noise
  acceleration, spectral density ``q``; measurement noise ``r``) run over the
  window, then predicted ahead.

Their settings (``m``; ``q``, ``r``) are chosen by grid search on the
**training** trajectories only (:meth:`fit`). The Kalman filter is our own,
vectorised over thousands of windows at once; ``tests/test_baselines.py``
checks it against ``filterpy.kalman.KalmanFilter`` step by step.
"""
from __future__ import annotations

import hashlib
import itertools

import numpy as np

from ..core import validate
from ..core.errors import ConfigError
from ..data import geo


def to_local(X, T):
    """Windows (N, W, 3) lat/lon/alt and times (N, W) -> ENU metres and seconds
    relative to each window's last report, plus the reference point (N, 3)."""
    ref = X[:, -1]
    e, n, u = geo.geodetic_to_enu(X[..., 0], X[..., 1], X[..., 2],
                                  ref[:, None, 0], ref[:, None, 1], ref[:, None, 2])
    return np.stack([e, n, u], -1), T - T[:, -1:], ref


def to_geodetic(P, ref):
    """ENU predictions (N, H, 3) around ``ref`` (N, 3) -> lat/lon/alt (N, H, 3)."""
    lat, lon, alt = geo.enu_to_geodetic(P[..., 0], P[..., 1], P[..., 2],
                                        ref[:, None, 0], ref[:, None, 1], ref[:, None, 2])
    return np.stack([lat, lon, alt], -1)


def future_times(tau, horizon):
    """tau_h = h * mean interval of the window, shape (N, horizon)."""
    mean_dt = -tau[:, 0] / (tau.shape[1] - 1)
    return mean_dt[:, None] * np.arange(1, horizon + 1)


def polyfit_predict(P, tau, tau_f, degree, m):
    """Least-squares polynomial of ``degree`` through the last ``m`` points, per axis."""
    Pm, tm = P[:, -m:], tau[:, -m:]
    A = np.stack([tm ** k for k in range(degree + 1)], -1)               # (N, m, d+1)
    AtA = A.transpose(0, 2, 1) @ A + 1e-9 * np.eye(degree + 1)
    coef = np.linalg.solve(AtA, A.transpose(0, 2, 1) @ Pm)               # (N, d+1, 3)
    Af = np.stack([tau_f ** k for k in range(degree + 1)], -1)           # (N, H, d+1)
    return Af @ coef


def kalman_cv(z, tau, tau_f, q, r, v0_std=30.0):
    """Constant-velocity Kalman filter over each row of ``z`` (M, W), one axis.

    ``q`` (M,) acceleration noise spectral density (m^2/s^3), ``r`` (M,)
    measurement std (m). Returns predicted positions at ``tau_f`` (M, H).
    The 2 x 2 algebra is written out per entry (``F P F^T + Q`` with ``F = [[1, dt], [0, 1]]``,
    ``H = [1, 0]``), without the matrix products' per-call overhead on the few tracks of one
    surveillance batch; ``tests/test_baselines.py`` checks it against filterpy's ``KalmanFilter``.
    """
    M, W = z.shape
    x0, x1 = z[:, 0].astype(float), np.zeros(M)                            # position, velocity
    p00, p01, p10, p11 = r ** 2 + np.zeros(M), np.zeros(M), np.zeros(M), v0_std ** 2 + np.zeros(M)
    r2 = r ** 2
    for k in range(1, W):
        dt = tau[:, k] - tau[:, k - 1]
        x0 = x0 + dt * x1                                                  # predict
        f00, f01 = p00 + dt * p10, p01 + dt * p11                          # F P (second row unchanged)
        p00 = (f00 + f01 * dt) + q * (dt ** 3 / 3)                         # (F P) F^T + Q
        p01 = f01 + q * (dt ** 2 / 2)
        p10 = (p10 + p11 * dt) + q * (dt ** 2 / 2)
        p11 = p11 + q * dt
        s = p00 + r2                                                       # update
        k0, k1 = p00 / s, p10 / s
        y = z[:, k] - x0
        x0, x1 = x0 + k0 * y, x1 + k1 * y
        p00, p01, p10, p11 = p00 - k0 * p00, p01 - k0 * p01, p10 - k1 * p00, p11 - k1 * p01
    return x0[:, None] + x1[:, None] * tau_f


class MotionModel:
    """Common interface: ``fit(X, T, Y)`` on training windows, then ``predict(X, T)``."""

    name = ""
    grid: dict = {}
    groups: tuple = ()   # settings searched jointly; () = the whole grid at once

    def __init__(self, horizon: int = 2, **params):
        for key, value in params.items():          # meaningful settings only (core.validate.MOTION_SETTINGS)
            problem = validate.motion_setting_problem(self.name, key, value)
            if problem:
                raise ConfigError(f"motion model {self.name}: {problem}")
        self.horizon = horizon
        self.params = params or {k: v[0] for k, v in self.grid.items()}

    def predict(self, X, T):
        P, tau, ref = to_local(np.asarray(X, float), np.asarray(T, float))
        return to_geodetic(self._predict_local(P, tau, future_times(tau, self.horizon)), ref)

    def fit(self, X, T, Y):
        """Grid search on training windows: pick the settings with the least mean 3D error.

        Settings in different ``groups`` are searched one group after the other,
        the others held at their current values. ``scores`` keeps the last search.
        The same model fitted again on the same windows (chapter 6 fits each motion model for both
        formulations) takes the settings found the first time (:data:`_FITS`).
        """
        key = (type(self).__name__, self.horizon, repr(self.grid), repr(self.groups), _digest(X, T, Y))
        if key in _FITS:
            params, self.scores = _FITS[key]
            self.params = dict(params)
            return self
        self._search(X, T, Y)
        _FITS[key] = (dict(self.params), dict(self.scores))
        while len(_FITS) > 64:
            _FITS.pop(next(iter(_FITS)))
        return self

    def _search(self, X, T, Y):
        P, tau, ref = to_local(np.asarray(X, float), np.asarray(T, float))
        e, n, u = geo.geodetic_to_enu(Y[..., 0], Y[..., 1], Y[..., 2],
                                      ref[:, None, 0], ref[:, None, 1], ref[:, None, 2])
        target = np.stack([e, n, u], -1)
        tau_f = future_times(tau, self.horizon)
        self.params = {k: v[0] for k, v in self.grid.items()}
        for group in self.groups or (tuple(self.grid),):
            self.scores = {}
            for values in itertools.product(*(self.grid[k] for k in group)):
                params = {**self.params, **dict(zip(group, values))}
                err = self._predict_local(P, tau, tau_f, **params) - target
                self.scores[values] = float(np.sqrt((err ** 2).sum(-1)).mean())
            self.params.update(zip(group, min(self.scores, key=self.scores.get)))


# fitted settings by (model, horizon, grid, windows): a grid search is deterministic, so a repeat gives these
_FITS: dict = {}


def _digest(*arrays) -> bytes:
    h = hashlib.blake2b()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype, a.shape)).encode())
        h.update(a.data)
    return h.digest()


class ConstantVelocity(MotionModel):
    name = "cv"
    grid = {"m": [2, 3, 4, 6, 8, 11, 15]}

    def _predict_local(self, P, tau, tau_f, **kw):
        m = min(kw.get("m", self.params["m"]), P.shape[1])
        return polyfit_predict(P, tau, tau_f, 1, m)


class ConstantAcceleration(MotionModel):
    name = "ca"
    grid = {"m": [3, 4, 6, 8, 11, 15]}

    def _predict_local(self, P, tau, tau_f, **kw):
        m = min(kw.get("m", self.params["m"]), P.shape[1])
        return polyfit_predict(P, tau, tau_f, 2, m)


class KalmanCV(MotionModel):
    name = "kf"
    grid = {"q_h": [0.01, 0.1, 0.5, 2.0, 10.0], "r_h": [1.0, 3.0, 10.0, 30.0],
            "q_v": [0.01, 0.1, 1.0], "r_v": [1.0, 3.0, 10.0]}
    groups = (("q_h", "r_h"), ("q_v", "r_v"))   # horizontal and vertical noise are independent

    def _predict_local(self, P, tau, tau_f, **kw):
        p = {**self.params, **kw}
        N = len(P)
        q = np.concatenate([np.full(2 * N, p["q_h"]), np.full(N, p["q_v"])])
        r = np.concatenate([np.full(2 * N, p["r_h"]), np.full(N, p["r_v"])])
        z = P.transpose(2, 0, 1).reshape(3 * N, -1)                       # axes stacked
        out = kalman_cv(z, np.tile(tau, (3, 1)), np.tile(tau_f, (3, 1)), q, r)
        return out.reshape(3, N, -1).transpose(1, 2, 0)
