r"""An online mixture: several predictors combined with weights learned on each trajectory as it flies.

Every expert (a residual network, the IMM, the Kalman filter, constant
velocity, ...) predicts the next reports of window ``(traj, t)``. Once the
report at step ``t' + h`` has arrived, the expert's horizon-``h`` prediction
made at ``t'`` has a known squared error :math:`e^2_{k}(t', h)`. At step ``t``
the mixture weighs expert ``k`` for horizon ``h`` by its discounted mean
squared error over the errors known *by then* (``t' + h <= t``, each discounted from
the step ``t' + h`` it became known), shrunk towards
its mean squared error on the validation flights :math:`m_{k,h}`:

.. math::

    \mathrm{MSE}_{k,h}(t) = \frac{\sum_{t' \le t-h} \lambda^{t-t'-h} e^2_k(t', h) + c\, m_{k,h}}
                                 {\sum_{t' \le t-h} \lambda^{t-t'-h} + c},
    \qquad
    w_{k,h}(t) \propto \mathrm{MSE}_{k,h}(t)^{-p},

and predicts :math:`\sum_k w_{k,h}(t)\, \hat p_k(t, h)`, the average taken in
East-North-Up metres at the window's last report (so the antimeridian and the
poles are not special). ``forget`` is :math:`\lambda`, ``pseudo`` :math:`c`,
``power`` :math:`p` (large ``power``: follow the leader). Only reports that
have already arrived move the weights: the mixture sees exactly what its
experts see. With one expert it *is* that expert; it can never be much worse
than the best of its experts on a trajectory once a few reports have been
scored, which is what makes it safe on data unlike its training data.
"""
from __future__ import annotations

import numpy as np

from ..core.errors import ConfigError
from ..data import geo
from ..data.windows import Windows


class OnlineMixture:
    """``experts``: fitted predictors; ``val_mse`` (K, H): each one's mean squared error (m²) per
    horizon on validation flights (the prior of the weights; equal if ``None``)."""

    def __init__(self, name: str, experts, val_mse=None, forget: float = 0.9, pseudo: float = 5.0,
                 power: float = 1.0):
        if not (0 < forget <= 1 and pseudo > 0 and power > 0):
            raise ConfigError("an online mixture needs forget in (0, 1], pseudo > 0 and power > 0, "
                              f"not {forget}, {pseudo}, {power}")
        self.name, self.experts = name, list(experts)
        self.val_mse = None if val_mse is None else np.asarray(val_mse, float)
        self.forget, self.pseudo, self.power = forget, pseudo, power
        self.weights: np.ndarray | None = None      # (K, R, N, H) after predict

    def fit(self, train: Windows) -> OnlineMixture:
        return self          # the experts are fitted by their builders; the weights are learned online

    def predict(self, win: Windows, formulation: str = "next") -> np.ndarray:
        return self.combine([e.predict(win, formulation) for e in self.experts], win)

    def combine(self, preds, win: Windows) -> np.ndarray:
        """The mixture (R, N, H, 3) geodetic of the experts' predictions ``preds`` [(R_k, N, H, 3)] on ``win``;
        an expert with one repeat (a motion model) is shared by every repeat."""
        local, truth, ref = _local(preds, win)
        w = self.combine_weights(((local - truth) ** 2).sum(-1), win.traj_id, win.t)
        w = np.where(np.isfinite(local).all(-1), w, 0.0)           # an expert without a prediction: weight 0
        total = w.sum(0, keepdims=True)
        w = np.divide(w, total, out=np.full_like(w, np.nan), where=total > 0)   # none at all: NaN
        self.weights = w
        mixed = (w[..., None] * np.nan_to_num(local)).sum(0)
        return from_enu(mixed, ref)

    def combine_weights(self, err2, traj_id, t) -> np.ndarray:
        """Weights (K, R, N, H) from squared errors ``err2`` (K, R, N, H), NaN where the target is
        unknown, of the rows ``(traj_id, t)``: each row sees only errors whose target was reported by t."""
        from scipy.signal import lfilter  # here: scipy.signal takes ~1.2 s to import

        K, R, N, H = err2.shape
        prior = np.ones((K, H)) if self.val_mse is None else self.val_mse[:, :H]
        S = np.zeros_like(err2)
        D = np.zeros((N, H))
        t = np.asarray(t, int)
        for tid in dict.fromkeys(traj_id):
            rows = np.flatnonzero(traj_id == tid)
            rows = rows[np.argsort(t[rows], kind="stable")]
            steps = t[rows]
            full = np.arange(steps[0], steps[-1] + 1)            # every step, so the discount counts steps
            pos = steps - steps[0]
            for h in range(1, H + 1):
                x = np.zeros((K, R, len(full)))
                d = np.zeros(len(full))
                e = err2[:, :, rows, h - 1]
                ok = np.isfinite(e).all((0, 1))
                shifted = pos[ok] + h                            # known from step t' + h on
                keep = shifted < len(full)
                x[:, :, shifted[keep]] = e[:, :, ok][:, :, keep]
                d[shifted[keep]] = 1.0
                S[:, :, rows, h - 1] = lfilter([1.0], [1.0, -self.forget], x, axis=-1)[:, :, pos]
                D[rows, h - 1] = lfilter([1.0], [1.0, -self.forget], d)[pos]
        return weights_from(S, D, prior[:, None, None, :], self.pseudo, self.power)


def weights_from(S, D, prior, pseudo: float, power: float) -> np.ndarray:
    """The mixture's rule: experts (axis 0) weighted by ((S + c m) / (D + c))^-p, normalised.
    ``S`` discounted squared errors, ``D`` discounted counts, ``prior`` validation errors m."""
    mse = (S + pseudo * prior) / (D + pseudo)
    score = -power * np.log(np.maximum(mse, 1e-6))
    w = np.exp(score - score.max(0, keepdims=True))
    return w / w.sum(0, keepdims=True)


def expert_mse(preds, win: Windows) -> np.ndarray:
    """Each expert's mean squared error (m²) per horizon, (K, H), over the known targets of ``win``."""
    local, truth, _ = _local(preds, win)
    return np.nanmean(((local - truth) ** 2).sum(-1), axis=(1, 2))


def _local(preds, win: Windows):
    """Experts (K, R, N, H, 3) and targets (N, H, 3) in ENU metres at each window's last report."""
    preds = [np.asarray(p, float) for p in preds]
    R = max(p.shape[0] for p in preds)
    ref = np.asarray(win.X, float)[:, -1]
    local = np.stack([to_enu(np.broadcast_to(p, (R,) + p.shape[1:]), ref) for p in preds])
    return local, to_enu(np.asarray(win.Y, float)[None], ref)[0], ref


def to_enu(Y, ref) -> np.ndarray:
    """Geodetic ``Y`` (R, N, H, 3) in ENU metres at each row's ``ref`` (N, 3)."""
    r = ref[None, :, None, :]
    e, n, u = geo.geodetic_to_enu(Y[..., 0], Y[..., 1], Y[..., 2], r[..., 0], r[..., 1], r[..., 2])
    return np.stack([e, n, u], -1)


def from_enu(local, ref) -> np.ndarray:
    """Inverse of :func:`to_enu`."""
    r = ref[None, :, None, :]
    lat, lon, alt = geo.enu_to_geodetic(local[..., 0], local[..., 1], local[..., 2], r[..., 0], r[..., 1], r[..., 2])
    return np.stack([lat, lon, alt], -1)
