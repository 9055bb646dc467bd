r"""Beyond the paper: a network that learns the correction to a motion model, in a local metric frame.

**Local frame.** Every window is expressed in East-North-Up metres at its last
input report (:func:`rlstm_utils.predictors.kinematics.to_local`) and divided by a scale
fitted on training windows. The same motion gives the same numbers anywhere:
across the antimeridian, near a pole, in any region. No degree differences.

**Residual over a prior.** A motion model (the *prior*: CV, Kalman or IMM,
fitted on training windows) extrapolates the window to the future times
:math:`\tau_h`; the network predicts the correction

.. math:: \hat{p}(\tau_h) = \mathrm{prior}(\tau_h) + s_{out}\, f_\theta\!\left(P / s_{in}\right)_h

so with zero output weights it *is* the prior, and online retraining (RLSTM's
loop, :func:`rlstm_utils.learning.online.run`) learns this trajectory's own deviation
from it (turn rate, acceleration, the receiver's noise). The windows are
ordinary :class:`~rlstm_utils.data.normalise.TrajectoryWindows` (3 features in, or 4 with
the report times; 3 per horizon out), so the native kernels train them unchanged.

**Plausibility gate.** A corrected prediction that implies a ground speed
far beyond the window's own (``gate_speed`` x its fastest leg + 10 m/s), or a
correction beyond ``gate_sigma`` training standard deviations, falls back to
the prior; :attr:`ResidualPredictor.fallbacks` counts them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.config import OnlineConfig
from ..data import geo
from ..data.normalise import TrajectoryWindows
from ..data.windows import Windows, stream_key
from ..learning import models, online
from . import baselines, kinematics
from .base import check_formulation, future_times


class Hold(kinematics.MotionModel):
    """The "prior" of a network that predicts absolute positions in the local frame: stay put."""

    name = "hold"

    def _predict_local(self, P, tau, tau_f, **kw):
        return np.zeros(tau_f.shape + (3,))


PRIORS = {**baselines.PHYSICS, "hold": Hold}


@dataclass
class LocalFrame:
    """Local ENU windows and residual targets around a fitted ``prior``."""

    prior: kinematics.MotionModel
    formulation: str = "next"           # which future times the prior and targets use
    scale_in: tuple = (1.0, 1.0, 1.0)   # metres per unit of the inputs (e, n, u)
    scale_out: tuple = (1.0, 1.0, 1.0)  # metres per unit of the correction
    n_features: int = 3                 # 3: positions; 4: and each report's time offset; 7: and velocities
    scale_v: float = 1.0                # m/s per unit of the velocity features (n_features 7)
    kind = "local"

    # -- fitting ------------------------------------------------------------
    @classmethod
    def fit(cls, prior: kinematics.MotionModel, train: Windows, formulation: str = "next",
            n_features: int = 3) -> LocalFrame:
        """Scales from training windows: the std of the inputs and of the prior's residuals,
        horizontal axes pooled (so the frame has no preferred direction)."""
        P, tau, ref = kinematics.to_local(train.X, train.T)
        res = _enu(train.Y, ref) - prior._predict_local(P, tau, future_times(train, formulation))
        pooled = lambda a: (max(np.sqrt((a[..., :2] ** 2).mean()), 1.0),) * 2 + (max(a[..., 2].std(), 0.5),)  # noqa: E731
        speed = float(max(np.sqrt((_velocities(P, tau)[..., :2] ** 2).mean()), 0.5))
        return cls(prior, formulation, pooled(P), pooled(res), n_features, speed)

    # -- windows ------------------------------------------------------------
    def encode(self, win: Windows):
        """Network inputs (N, W, F) float32, the prior's prediction (N, H, 3) ENU, and the
        references (ENU origin (N, 3), track heading (N,))."""
        return self.encode_at(win.X, win.T, future_times(win, self.formulation))

    def encode_at(self, X, T, tau_f):
        """:meth:`encode` for windows ``X`` (N, W, 3), times ``T`` (N, W) and future times
        ``tau_f`` (N, H) in seconds after each window's last report."""
        P, tau, ref = kinematics.to_local(np.asarray(X, float), np.asarray(T, float))
        prior = self.prior._predict_local(P, tau, np.asarray(tau_f, float))
        heading = _heading(P, tau)
        parts = [rotate(P, -heading) / np.asarray(self.scale_in)]
        if self.n_features == 7:
            parts.append(rotate(_velocities(P, tau), -heading) / self.scale_v)
        if self.n_features in (4, 7):
            parts.append(tau[..., None] / TIME_SCALE_S)
        z = np.concatenate(parts, -1)
        return z.astype(np.float32), prior, (ref, heading)

    def decode(self, z, prior, refs) -> np.ndarray:
        """Network outputs (..., N, H, F) to geodetic predictions (..., N, H, 3)."""
        ref, heading = refs
        z = np.asarray(z, float)[..., :3]
        local = prior + rotate(z * np.asarray(self.scale_out), heading)
        return np.stack([kinematics.to_geodetic(p, ref) for p in local.reshape(-1, *prior.shape)]).reshape(local.shape)

    def correction(self, z, refs) -> np.ndarray:
        """The correction in ENU metres, (..., N, H, 3)."""
        return rotate(np.asarray(z, float)[..., :3] * np.asarray(self.scale_out), refs[1])

    def windows(self, points, window: int = 15, horizon: int = 2) -> TrajectoryWindows:
        """Every window of one trajectory, ``points`` (n, 4) lat, lon, alt, t, as training data:
        inputs in the local frame, targets the prior's residual (zero past the end)."""
        pts = np.asarray(points, float)
        n = len(pts)
        K = max(0, n - window + 1)
        idx = np.arange(K)[:, None] + np.arange(window + horizon)
        exists = idx < n
        rows = pts[np.minimum(idx, n - 1)]
        win = Windows(np.zeros(K), np.arange(K) + window, rows[:, :window, :3], rows[:, :window, 3],
                      rows[:, window:, :3], np.zeros((K, 3)), np.ones((K, 3)), rows[:, window:, 3])
        if self.formulation == "at":                 # unknown future times (past the end): mean interval
            guess = future_times(win, "next") + win.T[:, -1:]
            win.T_f = np.where(exists[:, window:], win.T_f, guess)
        z_in, prior, refs = self.encode(win)
        target = rotate(_enu(win.Y, refs[0]) - prior, -refs[1]) / np.asarray(self.scale_out)
        if self.n_features > 3:                      # the extra columns are inputs only: target 0
            target = np.concatenate([target, np.zeros(target.shape[:-1] + (self.n_features - 3,))], -1)
        target[~exists[:, window:]] = 0.0
        Z = np.concatenate([z_in, target.astype(np.float32)], 1)
        return TrajectoryWindows(Z, np.zeros((K, 3)), np.ones((K, 3)), n, window, horizon)

    # -- saving -------------------------------------------------------------
    def to_dict(self) -> dict:
        return dict(kind=self.kind, prior=self.prior.name, prior_params=self.prior.params,
                    horizon=self.prior.horizon, formulation=self.formulation,
                    scale_in=list(self.scale_in), scale_out=list(self.scale_out), n_features=self.n_features,
                    scale_v=self.scale_v)

    @classmethod
    def from_dict(cls, d: dict) -> LocalFrame:
        prior = PRIORS[d["prior"]](horizon=d["horizon"], **d["prior_params"])
        return cls(prior, d["formulation"], tuple(d["scale_in"]), tuple(d["scale_out"]), d.get("n_features", 3),
                   d.get("scale_v", 1.0))


TIME_SCALE_S = 30.0     # time offsets enter as seconds / 30 (a window spans ~30 s at 2 s)


def _velocities(P, tau) -> np.ndarray:
    """Finite-difference velocities (N, W, 3) m/s between consecutive reports (the first repeats the second)."""
    v = np.diff(P, axis=1) / np.maximum(np.diff(tau, axis=1), 1e-3)[..., None]
    return np.concatenate([v[:, :1], v], 1)


def _heading(P, tau, m: int = 4) -> np.ndarray:
    """Direction of travel (rad from east) over the last ``m`` reports; 0 when hovering."""
    d = P[:, -1, :2] - P[:, -m, :2]
    return np.where(np.hypot(d[:, 0], d[:, 1]) > 1.0, np.arctan2(d[:, 1], d[:, 0]), 0.0)


def rotate(v, angle) -> np.ndarray:
    """Rotate the horizontal part of ``v`` (..., N, K, 3) anticlockwise by ``angle`` (N,) radians."""
    v = np.asarray(v, float)
    c, s_ = np.cos(angle)[:, None], np.sin(angle)[:, None]
    out = v.copy()
    out[..., 0] = c * v[..., 0] - s_ * v[..., 1]
    out[..., 1] = s_ * v[..., 0] + c * v[..., 1]
    return out


def _enu(Y, ref):
    e, n, u = geo.geodetic_to_enu(Y[..., 0], Y[..., 1], Y[..., 2],
                                  ref[:, None, 0], ref[:, None, 1], ref[:, None, 2])
    return np.stack([e, n, u], -1)


class ResidualPredictor:
    """A residual network over ``frame.prior``: frozen (``online=None``) or retrained online.

    ``model``: a pretrained LSTM ensemble (one copy per repeat) trained on
    ``frame.windows``; ``online``: an :class:`~rlstm_utils.core.config.OnlineConfig`
    for RLSTM's loop (guards on when ``online.clip > 0``).
    """

    def __init__(self, name: str, model: models.Ensemble, frame: LocalFrame, seeds=(),
                 online_cfg: OnlineConfig | None = None, gate_speed: float = 1.5, gate_sigma: float = 8.0,
                 progress: bool = False):
        self.name, self.model, self.frame, self.seeds = name, model, frame, list(seeds) or [0] * model.n_copies
        self.online_cfg, self.gate_speed, self.gate_sigma, self.progress = online_cfg, gate_speed, gate_sigma, progress
        self.fallbacks = self.resets = None
        self.fallback_mask: np.ndarray | None = None
        self.choice: dict | None = None       # set by default_model.load: what validation chose ...
        self.folder = None                    # ... and the checkpoint folder it was loaded from
        self._last = (None, None, None)       # (windows, formulation, prediction): an online mixture reuses it

    def fit(self, train: Windows) -> ResidualPredictor:
        return self          # pretrained by rlstm_utils.learning.training on frame.windows (chapter 6)

    def predict(self, win: Windows, formulation: str = "next") -> np.ndarray:
        if check_formulation(formulation) != self.frame.formulation:
            raise ValueError(f"{self.name} was trained for formulation {self.frame.formulation!r}, "
                             f"not {formulation!r}")
        if self._last[0] is win and self._last[1] == formulation:
            return self._last[2]                # the same windows again (an online mixture over this network)
        z_in, prior, ref = self.frame.encode(win)
        self._heading = ref[1]
        z = self._online(win) if self.online_cfg else models.predict(self.model, z_in)
        z = np.where(np.isfinite(z), z, np.inf)                       # a non-finite output fails the gate
        ok = self._plausible(win, z, prior)
        z = np.where(ok[..., None, None], z, 0.0)                     # fall back to the prior
        self.fallback_mask = ~ok
        self.fallbacks = (~ok).sum(1)
        out = self.frame.decode(z, prior, ref)
        out.flags.writeable = False           # shared with whoever asks again for the same windows
        self._last = (win, formulation, out)
        return out

    def predict_at(self, X, T, tau_f) -> np.ndarray:
        """Frozen prediction (R, N, H, 3) geodetic at future times ``tau_f`` (N, H) seconds after
        the last of the reports ``X`` (N, W, 3), ``T`` (N, W) -- for a live service. Horizons
        beyond those the network was trained for (``model.horizon``) use the prior alone."""
        X, T, tau_f = np.asarray(X, float), np.asarray(T, float), np.asarray(tau_f, float)
        H = self.model.horizon
        z_in, prior, refs = self.frame.encode_at(X, T, tau_f)
        z = np.zeros((self.model.n_copies,) + prior.shape[:2] + (self.model.n_features,), np.float32)
        if tau_f.shape[1] >= H:
            z[:, :, :H] = models.predict(self.model, z_in)
        win = Windows(np.zeros(len(X)), np.zeros(len(X)), X, T, np.zeros(prior.shape), np.zeros((len(X), 3)),
                      np.ones((len(X), 3)), T[:, -1:] + tau_f)
        self._heading = refs[1]
        ok = self._plausible(win, z, prior, tau_f)
        self.fallbacks = (~ok).sum(1)
        return self.frame.decode(np.where(ok[..., None, None], z, 0.0), prior, refs)

    def _plausible(self, win: Windows, z, prior, tau_f=None) -> np.ndarray:
        """(R, N): the correction is within ``gate_sigma`` and the implied speed within the gate."""
        P, tau, _ = kinematics.to_local(np.asarray(win.X, float), np.asarray(win.T, float))
        legs = np.linalg.norm(np.diff(P[..., :2], axis=1), axis=-1) / np.maximum(np.diff(tau, axis=1), 1e-3)
        vmax = self.gate_speed * legs.max(1) + 10.0                   # (N,) m/s
        tau_f = future_times(win, self.frame.formulation) if tau_f is None else tau_f
        local = prior + self.frame.correction(np.nan_to_num(z, posinf=1e9), (None, self._heading))
        speed = np.linalg.norm(local[..., 0, :2], axis=-1) / np.maximum(tau_f[:, 0], 1e-3)
        small = (np.abs(z[..., :3]) <= self.gate_sigma).all((-1, -2))
        return small & (speed <= vmax)

    def _online(self, win: Windows) -> np.ndarray:
        cfg = self.online_cfg
        ids = list(dict.fromkeys(win.traj_id))
        arrays = [self.frame.windows(win.points[i], cfg.window, cfg.horizon) for i in ids]
        partial = bool(np.isnan(win.Y).any())      # evaluate's partial windows: the last step of each flight
        res = online.run(self.model, arrays, self.seeds[:self.model.n_copies], cfg, progress=self.progress,
                         traj_keys=[stream_key(i) for i in ids], partial=partial)
        out = np.full((self.model.n_copies, len(win), cfg.horizon, self.model.n_features), np.nan, np.float32)
        index = {(tid, t): i for i, (tid, t) in enumerate(zip(win.traj_id, win.t))}
        for (r, j), p in res.predictions.items():
            pairs = [(k, index.get((ids[j], int(t)))) for k, t in enumerate(res.steps[:len(p)])]
            ks, rows = [k for k, i in pairs if i is not None], [i for _, i in pairs if i is not None]
            out[r, rows] = p[ks]
        self.resets = {(r, ids[j]): int(n) for (r, j), n in zip(res.copies, res.resets)}
        return out
