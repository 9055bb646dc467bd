r"""The online mixture of chapter 6 (:mod:`rlstm_utils.predictors.mixture`) as a live predictor.

The service calls :meth:`MixtureAdapter.update` with every long-enough track's
newest window before it predicts. For each track the adapter keeps the
window it saw last; when a new report arrives, every expert predicts that
report's position *from the previous window, at the report's real time*, and
the squared error updates the track's discounted error of that expert:

.. math:: S_k \leftarrow \lambda S_k + e_k^2, \qquad D \leftarrow \lambda D + 1 .

:meth:`~MixtureAdapter.predict_at` then weighs the experts by
:math:`((S_k + c\, m_k) / (D + c))^{-p}` with the validation errors
:math:`m_k` of the next report (the chapter's prior), the same weights for
every horizon, and averages their predictions in East-North-Up metres at the
last report. ``predict_at`` uses the track ids of the ``update`` call just before it (the
service's order, :func:`.predict.predict_tracks`); a track it has not seen, or a call without
``update`` (as in :func:`.conflicts.calibrate`), gets the validation weights: a fixed combination.
"""
from __future__ import annotations

import numpy as np

from ..predictors.mixture import OnlineMixture, from_enu, to_enu, weights_from
from ..predictors.residual import ResidualPredictor
from .predict import WINDOW, predict_at


class MixtureAdapter:
    """An :class:`~rlstm_utils.predictors.mixture.OnlineMixture` (a residual network and motion
    models) behind the service's predictor interface, its weights learned per track (hex ident)."""

    kind = "learned"

    def __init__(self, mixture: OnlineMixture, name: str | None = None):
        self.mixture, self.name = mixture, name or mixture.name
        self.experts = mixture.experts
        K = len(self.experts)
        self.prior = np.ones(K) if mixture.val_mse is None else np.asarray(mixture.val_mse, float)[:, 0]
        nets = [e for e in self.experts if isinstance(e, ResidualPredictor)]
        self.window = int(nets[0].model.window) if nets else WINDOW
        self.reset()

    def reset(self) -> None:
        """Forget every track (a new feed: hex idents of another feed are other UAVs)."""
        self.S: dict = {}          # track -> (K,) discounted squared errors
        self.D: dict = {}          # track -> discounted count
        self.last: dict = {}       # track -> (X, T) of the window seen last
        self._pending = None       # track ids of the update() just before predict_at
        self._to_score = None      # (ids, previous windows, times, taus, reached positions) to score

    # -- learning from the reports that arrive --------------------------------------------------
    def update(self, track_ids, X, T) -> None:
        """Note which tracks sent a new report since their last window; the experts are scored on it
        in the :meth:`predict_at` that follows, in the same call as the new predictions (one pass of
        each expert per batch)."""
        self._score_pending()
        X, T = np.asarray(X, float), np.asarray(T, float)
        rows = [i for i, tid in enumerate(track_ids)
                if tid in self.last and T[i, -1] > self.last[tid][1][-1] and self.last[tid][0].shape == X[i].shape]
        if rows:
            Xp = np.stack([self.last[track_ids[i]][0] for i in rows])
            Tp = np.stack([self.last[track_ids[i]][1] for i in rows])
            self._to_score = ([track_ids[i] for i in rows], Xp, Tp, T[rows, -1] - Tp[:, -1], X[rows, -1])
        for i, tid in enumerate(track_ids):
            self.last[tid] = (X[i].copy(), T[i].copy())
        self._pending = list(track_ids)

    def _score_pending(self, local=None) -> None:
        """Update the discounted errors with the experts' predictions ``local`` (K, n, H, 3) ENU of the
        noted reports (predicted here when not given)."""
        todo, self._to_score = self._to_score, None
        if todo is None:
            return
        ids, Xp, Tp, tau, reached = todo
        if local is None:
            local = self._local(self._experts_at(Xp, Tp, np.stack([tau, 2 * tau], 1)), Xp)
        truth = self._local(reached[None, :, None, :], Xp)[0]
        err2 = ((local[:, :, :1] - truth[:, :1]) ** 2).sum(-1)[..., 0]          # (K, n)
        lam = self.mixture.forget
        for j, tid in enumerate(ids):
            e = err2[:, j]
            if np.isfinite(e).all():
                self.S[tid] = lam * self.S.get(tid, np.zeros(len(e))) + e
                self.D[tid] = lam * self.D.get(tid, 0.0) + 1.0

    def forget(self, track_id) -> None:
        """Drop a track's state (the service's track expired)."""
        for d in (self.S, self.D, self.last):
            d.pop(track_id, None)

    # -- predicting -------------------------------------------------------------------------------
    def weights(self, track_ids) -> np.ndarray:
        """(K, N): each expert's weight for each track, from the errors it has seen."""
        S = np.stack([self.S.get(t, np.zeros(len(self.prior))) for t in track_ids], 1)
        D = np.array([self.D.get(t, 0.0) for t in track_ids])
        return weights_from(S, D, self.prior[:, None], self.mixture.pseudo, self.mixture.power)

    def predict_at(self, X, T, tau_f) -> np.ndarray:
        X, T, tau_f = np.asarray(X, float), np.asarray(T, float), np.asarray(tau_f, float)
        ids = self._pending if self._pending is not None and len(self._pending) == len(X) else [None] * len(X)
        self._pending = None
        todo, n = self._to_score, 0
        if todo is not None and X.shape[1:] == todo[1].shape[1:]:       # score and predict in one pass
            _, Xp, Tp, tau, _ = todo
            n = len(Xp)
            X_all, T_all = np.concatenate([Xp, X]), np.concatenate([Tp, T])
            tau_all = np.concatenate([tau[:, None] * np.arange(1, tau_f.shape[1] + 1), tau_f])
            local_all = self._experts_at(X_all, T_all, tau_all)
            self._score_pending(self._local(local_all[:, :n], Xp))
            local = self._local(local_all[:, n:], X)
        else:
            self._score_pending()
            local = self._local(self._experts_at(X, T, tau_f), X)           # (K, N, H, 3)
        w = self.weights(ids)[:, :, None, None]
        w = np.where(np.isfinite(local).all(-1, keepdims=True), w, 0.0)
        w = w / np.maximum(w.sum(0, keepdims=True), 1e-12)
        return from_enu((w * np.nan_to_num(local)).sum(0)[None], X[:, -1])[0]

    def _experts_at(self, X, T, tau_f) -> np.ndarray:
        """Every expert's positions (K, N, H, 3) at ``tau_f``; a network's repeats averaged."""
        out = []
        for e in self.experts:
            if isinstance(e, ResidualPredictor):
                out.append(np.asarray(e.predict_at(X, T, tau_f), float).mean(0))
            else:
                out.append(predict_at(e.model, X, T, tau_f))
        return np.stack(out)

    @staticmethod
    def _local(Y, X) -> np.ndarray:
        """Geodetic ``Y`` (K, N, H, 3) in ENU metres at each window's last report."""
        return to_enu(Y, X[:, -1])
