r"""A learned predictor used only where it has earned it: each track's own hindcast decides.

A network fitted on one generator can be wrong in ways its training never showed: a climb through another
UAV's level, a manned helicopter, reports sparser or noisier than any it saw. The filter it corrects is
wrong too, but in ways that are known and bounded. So, per track and per batch, both are asked the question
whose answer is already in: from the track's reports up to :math:`t - L` (:math:`L` = ``lead_s``, 20 s, the
middle of the probe's look-aheads), where is it at :math:`t`, its latest report? With :math:`e_\text{net}`
and :math:`e_\text{filter}` the two 3D errors of that hindcast,

.. math:: \text{use the network} \iff e_\text{net} \le \rho\, e_\text{filter} + s

(:math:`\rho` = ``ratio`` = 1, :math:`s` = ``slack_m`` = 5 m, about the reports' noise: below it neither is
told apart). Otherwise the track is predicted by the filter for this batch, and its spread, its alerts'
``predictor`` and the service's ``predicted_by_*`` counts say so. A track too young for a hindcast (fewer
than the network's ``min_points`` reports up to :math:`t - L`) keeps the network, as without the gate. It is
causal: only reports already received are used.

This is chapter 6's online mixture idea (each predictor judged by its own recent errors on the track) at the
look-ahead that matters for conflicts, as a switch rather than a blend, so that where the network has not
earned trust the probe sees exactly the filter's predictions and spread.
"""
from __future__ import annotations

import numpy as np

from ..data import geo

EXTRA = 40            # reports kept beyond the network's window, for the hindcast's own window (>= 20 s at 2 Hz)


class Hindcast:
    """``inner`` (a learned predictor with ``window``, ``min_points``, ``predict_at``, optionally ``scale`` and
    ``spread``) behind a per-track gate: :meth:`accepts` says which tracks it predicts."""

    kind = "learned"
    pads = True

    def __init__(self, inner, lead_s: float = 20.0, ratio: float = 1.0, slack_m: float = 5.0, name: str = ""):
        self.inner, self.lead_s, self.ratio, self.slack_m = inner, float(lead_s), float(ratio), float(slack_m)
        self.name = name or f"{inner.name}-hindcast"
        self.window = int(inner.window) + EXTRA
        self.min_points = int(inner.min_points)
        self.fallback = getattr(inner, "fallback", "cv")
        if getattr(inner, "spread", None) is not None:
            self.spread = inner.spread
        self.net = getattr(inner, "net", None)

    def _now(self, X, T):
        w = int(self.inner.window)
        return X[:, -w:], T[:, -w:]

    def predict_at(self, X, T, tau_f):
        return self.inner.predict_at(*self._now(np.asarray(X, float), np.asarray(T, float)), tau_f)

    def scale(self, X, T, tau_f):
        return self.inner.scale(*self._now(np.asarray(X, float), np.asarray(T, float)), tau_f)

    def hindcast(self, X, T, motion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per window (padded, oldest first): whether a hindcast exists, and the network's and ``motion``'s 3D
        errors (m) at the latest report, predicted from the reports up to ``lead_s`` before it (NaN without)."""
        X, T = np.asarray(X, float), np.asarray(T, float)
        n, W = T.shape
        k = (T <= (T[:, -1] - self.lead_s)[:, None]).sum(1) - 1          # the last report L or more before
        first = (T > T[:, :1]).argmax(1) - 1                               # the first real report (pads repeat it)
        first = np.where((T > T[:, :1]).any(1), first, W - 1)
        ok = (k >= 0) & (k - first + 1 >= self.min_points)
        e_net, e_mot = np.full(n, np.nan), np.full(n, np.nan)
        if not ok.any():
            return ok, e_net, e_mot
        rows = np.flatnonzero(ok)
        kk = k[rows]
        w = int(self.inner.window)
        idx = np.clip(kk[:, None] - w + 1 + np.arange(w), 0, None)
        Xh, Th = X[rows[:, None], idx], T[rows[:, None], idx]
        lag = (T[rows, -1] - T[rows, kk])[:, None]
        p_net = self.inner.predict_at(Xh, Th, lag)[:, 0]
        wm = int(min(getattr(motion, "window", 15), 15))
        idm = np.clip(kk[:, None] - wm + 1 + np.arange(wm), first[rows][:, None], None)
        p_mot = motion.predict_at(X[rows[:, None], idm], T[rows[:, None], idm], lag)[:, 0]
        last = X[rows, -1]
        for out, p in ((e_net, p_net), (e_mot, p_mot)):
            e, nn, u = geo.geodetic_to_enu(p[:, 0], p[:, 1], p[:, 2], last[:, 0], last[:, 1], last[:, 2])
            out[rows] = np.sqrt(e ** 2 + nn ** 2 + u ** 2)
        return ok, e_net, e_mot

    def accepts(self, X, T, motion) -> np.ndarray:
        """Which windows the network predicts: those without a hindcast, and those where its hindcast error is
        at most ``ratio`` times the filter's plus ``slack_m``."""
        ok, e_net, e_mot = self.hindcast(X, T, motion)
        return ~ok | (e_net <= self.ratio * e_mot + self.slack_m)


__all__ = ["EXTRA", "Hindcast"]
