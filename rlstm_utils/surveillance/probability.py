r"""Conflict probability: how likely a pair loses separation within the look-ahead.

For tracks :math:`a`, :math:`b` predicted at look-ahead :math:`\tau` with means :math:`\mu_a, \mu_b` and
independent Gaussian errors of per-axis sigmas :math:`\sigma_a(\tau), \sigma_b(\tau)` (horizontal, isotropic;
vertical apart, :mod:`.uncertainty`), the relative position is Gaussian with mean
:math:`d = \mu_a - \mu_b` and per-axis variance :math:`\sigma^2 = \sigma_a^2 + \sigma_b^2`. Loss of
separation at :math:`\tau` is :math:`|d_h| < H` and :math:`|d_v| < V`; with the axes independent

.. math:: P(\tau) = F_{\chi'^2_2}\!\big(H^2/\sigma_h^2;\ |d_h|^2/\sigma_h^2\big)\;
          \Big[\Phi\big(\tfrac{V - d_v}{\sigma_v}\big) - \Phi\big(\tfrac{-V - d_v}{\sigma_v}\big)\Big]

(the horizontal factor is the non-central chi-square with 2 degrees of freedom: the chance that a 2D
Gaussian falls in a disc). The alert quantity is :math:`\max_\tau P(\tau)`, the per-look-ahead marginal
maximum -- a lower bound of the probability of a loss at some time in the look-ahead (Paielli and
Erzberger's conflict probability for free flight, in its per-time form) that needs no error model
correlated along :math:`\tau`. It is taken over the probe's common look-ahead times *and* each segment's
point of closest horizontal approach of the predicted centres, so a fast encounter between two sample
times is not missed.
"""
from __future__ import annotations

import numpy as np
from scipy.stats import ncx2, norm


def loss_probability(d_h2: np.ndarray, d_v: np.ndarray, var_h: np.ndarray, sig_v: np.ndarray,
                     min_h: float, min_v: float) -> np.ndarray:
    """P(loss of separation) at one time, elementwise: squared horizontal distance ``d_h2`` and vertical
    offset ``d_v`` of the relative mean, per-axis horizontal variance ``var_h`` and vertical sigma ``sig_v``."""
    var_h = np.maximum(var_h, 1e-6)
    sig_v = np.maximum(sig_v, 1e-3)
    ph = ncx2.cdf(min_h * min_h / var_h, 2, d_h2 / var_h)
    pv = norm.cdf((min_v - d_v) / sig_v) - norm.cdf((-min_v - d_v) / sig_v)
    return ph * pv


def probe(pos: np.ndarray, s: np.ndarray, sig_h: np.ndarray, sig_v: np.ndarray, pairs: np.ndarray,
          min_h: float = 50.0, min_v: float = 15.0) -> dict[str, np.ndarray]:
    """Conflict probability of ``pairs`` (P, 2) on paths ``pos`` (N, S, 3) (x, y, z metres) at common times
    ``s`` (S,) seconds from now, with per-axis sigmas ``sig_h``, ``sig_v`` (N, S).

    Returns arrays (P,): ``probability`` (max over the times and the segments' closest approaches) and
    ``t_max`` (seconds from now at which it is reached).
    """
    a, b = pairs[:, 0], pairs[:, 1]
    d = pos[a] - pos[b]                                              # (P, S, 3)
    vh = sig_h[a] ** 2 + sig_h[b] ** 2
    sv = np.sqrt(sig_v[a] ** 2 + sig_v[b] ** 2)
    # each segment's closest horizontal approach of the centres, with the sigmas interpolated there
    d0, dd = d[:, :-1], d[:, 1:] - d[:, :-1]
    a2 = dd[..., 0] ** 2 + dd[..., 1] ** 2
    u = np.clip(-(d0[..., 0] * dd[..., 0] + d0[..., 1] * dd[..., 1]) / np.maximum(a2, 1e-12), 0.0, 1.0)
    dc = d0 + u[..., None] * dd
    vc = vh[:, :-1] + u * (vh[:, 1:] - vh[:, :-1])
    svc = sv[:, :-1] + u * (sv[:, 1:] - sv[:, :-1])
    tc = s[:-1] + u * np.diff(s)
    D = np.concatenate([d, dc], 1)
    p = loss_probability(D[..., 0] ** 2 + D[..., 1] ** 2, D[..., 2], np.concatenate([vh, vc], 1),
                         np.concatenate([sv, svc], 1), min_h, min_v)
    times = np.concatenate([np.broadcast_to(s, (len(pairs), len(s))), tc], 1)
    k = np.argmax(p, 1) if len(pairs) else np.zeros(0, int)
    rows = np.arange(len(pairs))
    return {"probability": p[rows, k], "t_max": times[rows, k]}


__all__ = ["loss_probability", "probe"]
