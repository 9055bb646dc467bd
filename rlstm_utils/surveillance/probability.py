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
from scipy.special import chdtr, chndtr, ndtr

from ..learning import native
from .conflicts import relative

NATIVE = True          # the far-pair test in the native kernels where they build (False: NumPy's, the same pairs)
NEGLIGIBLE_Z = 4.0     # a pair this many sigmas outside the minima on either axis: P < 3.2e-5, taken as 0


def ncx2_cdf_2(x: np.ndarray, nc: np.ndarray) -> np.ndarray:
    """``scipy.stats.ncx2.cdf(x, 2, nc)`` to the bit for ``x > 0``, ``nc >= 0`` (what it computes: the non-central
    chi-square's ``chndtr``, the central one's ``chdtr`` where ``nc == 0``), without importing scipy.stats: that
    takes ~0.6 s, in every ``follow`` process."""
    return np.where(nc != 0, chndtr(x, 2.0, nc), chdtr(2.0, x))


def loss_probability(d_h2: np.ndarray, d_v: np.ndarray, var_h: np.ndarray, sig_v: np.ndarray,
                     min_h: float, min_v: float, floor: float = 0.0) -> np.ndarray:
    r"""P(loss of separation) at one time, elementwise: squared horizontal distance ``d_h2`` and vertical
    offset ``d_v`` of the relative mean, per-axis horizontal variance ``var_h`` and vertical sigma ``sig_v``.

    Where the mean lies more than ``NEGLIGIBLE_Z`` sigmas outside the minima on an axis the probability is
    below :math:`\Phi(-4) = 3.2 \cdot 10^{-5}` (the disc lies beyond a half-plane that far away) and is
    returned as 0 without the costly non-central chi-square: the probe's thresholds are far above that.

    ``floor``: probabilities below it are not wanted (the probe keeps a pair at its alert book's lower threshold);
    where an upper bound of the horizontal factor -- the disc's chance is at most that of the strip
    :math:`|x \cdot \hat d| < H`, :math:`\Phi((H - |d|) / \sigma)`, and at most its area times the peak
    density, :math:`H^2 / 2\sigma^2` -- times the vertical factor is below it, 0 is returned without the
    non-central chi-square. Every value at or above ``floor`` is the one computed without it, to the bit."""
    var_h = np.maximum(var_h, 1e-6)
    sig_v = np.maximum(sig_v, 1e-3)
    sig_h = np.sqrt(var_h)
    near = (np.sqrt(d_h2) - min_h < NEGLIGIBLE_Z * sig_h) & (np.abs(d_v) - min_v < NEGLIGIBLE_Z * sig_v)
    out = np.zeros(np.broadcast(d_h2, d_v, var_h, sig_v).shape)
    if near.any():
        dh2, dv, vh, sv = (np.broadcast_to(x, out.shape)[near] for x in (d_h2, d_v, var_h, sig_v))
        pv = ndtr((min_v - dv) / sv) - ndtr((-min_v - dv) / sv)             # scipy.stats.norm.cdf
        if floor > 0:
            bound = pv * np.minimum(ndtr((min_h - np.sqrt(dh2)) / np.sqrt(vh)), min_h * min_h / (2 * vh))
            wanted = bound * (1 + 1e-9) >= floor                             # (a margin for the bound's rounding)
            near[near] = wanted
            dh2, vh, pv = dh2[wanted], vh[wanted], pv[wanted]
        ph = ncx2_cdf_2(min_h * min_h / vh, dh2 / vh)
        out[near] = ph * pv
    return out


def probe(pos: np.ndarray, s: np.ndarray, sig_h: np.ndarray, sig_v: np.ndarray, pairs: np.ndarray,
          min_h: float = 50.0, min_v: float = 15.0, grid=None, rho: np.ndarray | None = None,
          stretch: float | None = None, frame=None, floor: float = 0.0) -> dict[str, np.ndarray]:
    """Conflict probability of ``pairs`` (P, 2) on paths ``pos`` (N, S, 3) (x, y, z metres) at common times
    ``s`` (S,) seconds from now, with per-axis sigmas ``sig_h``, ``sig_v`` (N, S).

    Returns arrays (P,): ``probability`` (max over the times and the segments' closest approaches) and
    ``t_max`` (seconds from now at which it is reached). Pairs whose centres stay more than
    ``NEGLIGIBLE_Z`` horizontal sigmas outside the minimum all along the look-ahead (a point of a segment is
    within half its length of an end) get 0 without the full computation. That test runs on the plane, its
    distances divided by the plane's largest stretch (``stretch``, else :meth:`.tracks.Grid.path_stretch` of
    the pairs' paths): a lower bound of the true distances. With ``grid`` the pairs it keeps are measured in
    each pair's local frame (:func:`.conflicts.relative`; ``frame``: its maps, precomputed). ``rho`` (P,): the
    correlation of each pair's errors on every axis (:func:`motion_correlation`; default 0, independent), so
    that the relative position's variance on an axis is sigma_a^2 + sigma_b^2 - 2 rho sigma_a sigma_b.
    ``floor``: the lowest probability wanted (:func:`loss_probability`): a pair below it may come back lower, one
    at or above it (its probability and ``t_max``) exactly as without it. The far-pair test runs in the native
    kernels where they build (:func:`rlstm_utils.learning.native.pairs_near`), else in NumPy: the same pairs.
    """
    out = {"probability": np.zeros(len(pairs)), "t_max": np.zeros(len(pairs))}
    if not len(pairs):
        return out
    rho = None if rho is None or not np.any(rho) else np.asarray(rho, float)
    div = 0.0
    if grid is not None and grid.origin is not None:   # a true distance is at least the plane's over its stretch
        stretch = grid.path_stretch(pos[np.unique(pairs)]) if stretch is None else stretch
        div = 1.001 * stretch                          # (with a margin for a path's bend)
    near = native.pairs_near(pos, sig_h, sig_v, pairs, rho, min_h, min_v, NEGLIGIBLE_Z, div) if NATIVE else None
    k = np.flatnonzero(_near_numpy(pos, sig_h, sig_v, pairs, rho, min_h, min_v, div) if near is None else near)
    if len(k):
        a, b = pairs[k, 0], pairs[k, 1]
        vh, sv = _variances(sig_h[a], sig_h[b], sig_v[a], sig_v[b], None if rho is None else rho[k])
        d = np.stack(relative(pos, pairs[k], grid, frame), -1)              # (P, S, 3), in each pair's frame
        p, t = _probe(d, s, vh, sv, min_h, min_v, floor)
        out["probability"][k], out["t_max"][k] = p, t
    return out


def _variances(sha, shb, sva, svb, rho):
    """The relative position's horizontal variance and vertical sigma (P, S) from the two tracks' sigmas."""
    vh, sv = sha ** 2 + shb ** 2, np.sqrt(sva ** 2 + svb ** 2)
    if rho is not None:
        vh = vh - _shared(rho, sha, shb)
        sv = np.sqrt(np.maximum(sv ** 2 - _shared(rho, sva, svb), 0.0))
    return vh, sv


def _near_numpy(pos, sig_h, sig_v, pairs, rho, min_h, min_v, div) -> np.ndarray:
    """The pairs (a boolean, P) that come within ``NEGLIGIBLE_Z`` sigmas of the minima on both axes on some segment:
    what :func:`probe` must compute (:func:`rlstm_utils.learning.native.pairs_near` is this test in C). A segment
    is far horizontally when the centres' distance at its ends, less half its length (a point of a segment is
    within that of an end), on the plane over ``div`` (0: none), stays ``NEGLIGIBLE_Z`` sigmas beyond the minimum;
    vertically when both ends lie on one side, the nearer one that far beyond it (the larger end's sigma, floored at
    1 mm as :func:`loss_probability` floors it, with a margin for rounding). Every point :func:`probe` evaluates
    on a far segment is one :func:`loss_probability` returns as 0."""
    a, b = pairs[:, 0], pairs[:, 1]
    dx, dy, dz = (pos[a, :, c] - pos[b, :, c] for c in range(3))
    vh, vv = sig_h[a] ** 2 + sig_h[b] ** 2, sig_v[a] ** 2 + sig_v[b] ** 2
    if rho is not None:
        vh = vh - _shared(rho, sig_h[a], sig_h[b])
        vv = vv - _shared(rho, sig_v[a], sig_v[b])
    sh, sv = np.sqrt(vh), np.maximum(np.sqrt(np.maximum(vv, 0.0)), 1e-3)
    dist = np.hypot(dx, dy)
    lower = np.minimum(dist[:, :-1], dist[:, 1:]) - 0.5 * np.hypot(np.diff(dx), np.diff(dy))
    if div > 0:
        lower = lower / div
    far_h = lower - min_h > NEGLIGIBLE_Z * np.maximum(sh[:, :-1], sh[:, 1:])
    z0, z1 = dz[:, :-1], dz[:, 1:]
    side = ((z0 > 0) & (z1 > 0)) | ((z0 < 0) & (z1 < 0))
    gap = np.minimum(np.abs(z0), np.abs(z1)) - min_v
    far_v = side & (gap > NEGLIGIBLE_Z * np.maximum(sv[:, :-1], sv[:, 1:]) * (1 + 1e-9) + 1e-9)
    return ~(far_h | far_v).all(1)


def _shared(rho: np.ndarray, sa: np.ndarray, sb: np.ndarray) -> np.ndarray:
    """``2 rho sa sb`` (P, S), exactly 0 where ``rho`` is 0 (even for an infinite sigma)."""
    with np.errstate(invalid="ignore"):
        return np.where(rho[:, None] > 0, 2 * rho[:, None] * sa * sb, 0.0)


def _probe(d, s, vh, sv, min_h, min_v, floor=0.0):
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
                         np.concatenate([sv, svc], 1), min_h, min_v, floor)
    times = np.concatenate([np.broadcast_to(s, (len(d), len(s))), tc], 1)
    k = np.argmax(p, 1)
    rows = np.arange(len(d))
    return p[rows, k], times[rows, k]


def motion_correlation(pos: np.ndarray, s: np.ndarray, pairs: np.ndarray, rho_max: float) -> np.ndarray:
    """A correlation (P,) for each pair's errors from how alike the two tracks move now: ``rho_max`` times the
    overlap of their predicted 3D velocities over the first probe step, ``max(0, v_a . v_b) /
    max(|v_a|, |v_b|)^2`` (1 for the same velocity, 0 for crossing or opposite tracks, small for one much
    slower or one climbing past the other); 0 where both are slower than 1 m/s. Two UAVs flying the same
    mission side by side or stacked turn and climb together, so a predictor errs alike for both and their
    relative position is surer than two independent errors say."""
    if not rho_max or not len(pairs):
        return np.zeros(len(pairs))
    v = (pos[:, 1] - pos[:, 0]) / max(float(s[1] - s[0]), 1e-9)
    va, vb = v[pairs[:, 0]], v[pairs[:, 1]]
    top = np.maximum(np.einsum("ij,ij->i", va, vb), 0.0)
    big = np.maximum(np.einsum("ij,ij->i", va, va), np.einsum("ij,ij->i", vb, vb))
    return np.where(big > 1.0, rho_max * top / np.maximum(big, 1e-12), 0.0)


__all__ = ["loss_probability", "motion_correlation", "probe"]
