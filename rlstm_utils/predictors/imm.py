r"""Interacting multiple model (IMM) tracker: a motion model that expects turns.

Horizontal plane, state :math:`x = (e, n, v_e, v_n)`, three linear modes
:math:`j` with turn rates :math:`\omega_j \in \{0, +\omega, -\omega\}`
(constant velocity, coordinated turn left, coordinated turn right):

.. math::

    F_j(\Delta) = \begin{pmatrix} I & B(\omega_j, \Delta) \\ 0 & A(\omega_j \Delta) \end{pmatrix},
    \quad A(a) = \begin{pmatrix} \cos a & -\sin a \\ \sin a & \cos a \end{pmatrix},
    \quad B = \frac{1}{\omega_j} \begin{pmatrix} \sin a & \cos a - 1 \\ 1 - \cos a & \sin a \end{pmatrix}

(:math:`a = \omega_j \Delta`; :math:`B \to \Delta I` as :math:`\omega_j \to 0`), white-noise
acceleration :math:`Q(\Delta) = q \begin{pmatrix} \Delta^3/3 & \Delta^2/2 \\ \Delta^2/2 & \Delta
\end{pmatrix} \otimes I` for every mode, :math:`H = (I \; 0)`, :math:`R = r^2 I`. The modes switch
as a Markov chain, :math:`M_{ij} = P(j \mid i) = 1 - p` if :math:`i = j`, else :math:`p / 2`.

Each report :math:`k` (interval :math:`\Delta_k`, irregular) is one cycle of
``filterpy.kalman.IMMEstimator`` (``predict`` then ``update``):

1. mixing: :math:`\bar c_j = \sum_i \mu_i M_{ij}`, :math:`w_{ij} = M_{ij} \mu_i / \bar c_j`,
   :math:`x^0_j = \sum_i w_{ij} x_i`,
   :math:`P^0_j = \sum_i w_{ij} [P_i + (x_i - x^0_j)(x_i - x^0_j)^\top]`;
2. each mode predicts with :math:`F_j(\Delta_k), Q(\Delta_k)` and updates with :math:`z_k`;
3. :math:`\mu_j \propto \bar c_j \, \mathcal{N}(y_j; 0, S_j)` (innovation :math:`y_j`, its
   covariance :math:`S_j`).

Prediction ahead: each mode's last posterior is propagated without further
mixing, and weighted by the mode probabilities the chain gives ``h`` reports
later, :math:`\hat p(\tau_h) = \sum_j (\mu M^h)_j \, [F_j(\tau_h) x_j]_{e,n}`.
(``IMMEstimator.predict`` would instead mix again at every future report and
combine with :math:`\mu`, not :math:`\mu M^h`.) The vertical axis is the
constant-velocity Kalman filter :func:`rlstm_utils.predictors.kinematics.kalman_cv`. The
filter starts at the first report at rest (velocity std ``v0_std``) with equal
mode probabilities. ``tests/test_imm.py`` checks every step against
``IMMEstimator`` with ``KalmanFilter`` members (which update in Joseph form and
floor a likelihood at the smallest float; here mode probabilities are kept in logs).

Cost: one IMM run over 50,000 windows of 15 reports takes ~0.4 s on one core in the native
kernels (:func:`rlstm_utils.learning.native.imm_filter`; ~3.3 s as NumPy steps); :meth:`IMM.fit` runs it at
most 14 times.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from . import kinematics


@dataclass
class IMMState:
    """Every mode's estimate for M windows: ``x`` (M, J, 4), ``P`` (M, J, 4, 4), ``mu`` (M, J)."""

    x: np.ndarray
    P: np.ndarray
    mu: np.ndarray


def turn_rates(omega: float) -> np.ndarray:
    """The modes' turn rates: CV, CT(+omega) (left, anticlockwise), CT(-omega)."""
    return np.array([0.0, omega, -omega])


def markov(p_switch: float, n_modes: int = 3) -> np.ndarray:
    """Transition matrix M[i, j] = P(mode j next | mode i now): stay 1 - p, else p spread evenly.

    As ``IMMEstimator`` uses it (``cbar = mu @ M``; its docstring states the transpose).
    """
    trans = np.full((n_modes, n_modes), p_switch / (n_modes - 1))
    np.fill_diagonal(trans, 1 - p_switch)
    return trans


def transition(rates: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """F_j(dt) of every mode: ``rates`` (J,), ``dt`` (M,) -> (M, J, 4, 4)."""
    a = rates * dt[:, None]
    s_w = dt[:, None] * np.sinc(a / np.pi)                        # sin(a) / omega
    c_w = a * dt[:, None] / 2 * np.sinc(a / (2 * np.pi)) ** 2     # (1 - cos a) / omega
    F = np.zeros(a.shape + (4, 4))
    F[..., 0, 0] = F[..., 1, 1] = 1
    F[..., 0, 2], F[..., 0, 3], F[..., 1, 2], F[..., 1, 3] = s_w, -c_w, c_w, s_w
    F[..., 2, 2], F[..., 2, 3], F[..., 3, 2], F[..., 3, 3] = np.cos(a), -np.sin(a), np.sin(a), np.cos(a)
    return F


def process_noise(q: float, dt: np.ndarray) -> np.ndarray:
    """Q(dt), white-noise acceleration on each axis: (M,) -> (M, 4, 4)."""
    Q = np.zeros((len(dt), 4, 4))
    for i in range(2):
        Q[:, i, i], Q[:, i + 2, i + 2] = q * dt ** 3 / 3, q * dt
        Q[:, i, i + 2] = Q[:, i + 2, i] = q * dt ** 2 / 2
    return Q


def imm_init(z0: np.ndarray, r: float, v0_std: float = 30.0, n_modes: int = 3) -> IMMState:
    """At the first report ``z0`` (M, 2), at rest, every mode equally likely."""
    M = len(z0)
    x = np.zeros((M, n_modes, 4))
    x[..., :2] = z0[:, None]
    P = np.zeros((M, n_modes, 4, 4))
    P[..., [0, 1], [0, 1]], P[..., [2, 3], [2, 3]] = r ** 2, v0_std ** 2
    return IMMState(x, P, np.full((M, n_modes), 1 / n_modes))


def imm_step(s: IMMState, z: np.ndarray, dt: np.ndarray, rates: np.ndarray, q: float, r: float,
             trans: np.ndarray) -> IMMState:
    """One report: mix, predict every mode over ``dt`` (M,), update with ``z`` (M, 2)."""
    cbar = s.mu @ trans                                               # (M, J) predicted mode probabilities
    w = trans * s.mu[:, :, None] / cbar[:, None, :]                   # w[m, i, j]
    # mixing, centred on the combined estimate so the spread term stays small
    xbar = np.einsum("mj,mjd->md", s.mu, s.x)
    d = s.x - xbar[:, None]
    x0 = xbar[:, None] + np.einsum("mij,mid->mjd", w, d)
    e = x0 - xbar[:, None]
    G = (s.P + d[..., :, None] * d[..., None, :]).reshape(len(d), -1, 16)
    P0 = (w.transpose(0, 2, 1) @ G).reshape(s.P.shape) - e[..., :, None] * e[..., None, :]
    # predict
    F = transition(rates, dt)
    x = np.einsum("mjab,mjb->mja", F, x0)
    P = F @ P0 @ np.ascontiguousarray(F.swapaxes(-1, -2)) + process_noise(q, dt)[:, None]   # contiguous: 2x faster
    # update, H = [I 0]: closed-form 2x2 inverse of S
    y = z[:, None] - x[..., :2]
    S = P[..., :2, :2] + r ** 2 * np.eye(2)
    det = S[..., 0, 0] * S[..., 1, 1] - S[..., 0, 1] * S[..., 1, 0]
    Sinv = np.stack([np.stack([S[..., 1, 1], -S[..., 0, 1]], -1),
                     np.stack([-S[..., 1, 0], S[..., 0, 0]], -1)], -2) / det[..., None, None]
    K = P[..., :, :2] @ Sinv                                          # (M, J, 4, 2)
    x = x + np.einsum("mjab,mjb->mja", K, y)
    P = P - K @ np.ascontiguousarray(P[..., :2, :])
    # mode probabilities, in logs so that unlikely modes do not underflow
    loglik = -0.5 * np.einsum("mja,mjab,mjb->mj", y, Sinv, y) - 0.5 * np.log(det) - np.log(2 * np.pi)
    logmu = np.log(cbar) + loglik
    mu = np.exp(logmu - logmu.max(1, keepdims=True))
    return IMMState(x, P, mu / mu.sum(1, keepdims=True))


def imm_filter(z: np.ndarray, tau: np.ndarray, omega: float, q: float, r: float, p_switch: float,
               v0_std: float = 30.0) -> IMMState:
    """Run the IMM over every window: ``z`` (M, W, 2) positions at times ``tau`` (M, W). In the native
    kernels when they are available (:func:`rlstm_utils.learning.native.imm_filter`, ~50x faster), else the
    NumPy steps below (:func:`imm_filter_numpy`); the two agree to rounding."""
    from ..learning import native

    rates, trans = turn_rates(omega), markov(p_switch)
    if z.shape[1] >= 1 and len(z):
        out = native.imm_filter(z, tau, rates, trans, q, r, v0_std)
        if out is not None:
            return IMMState(*out)
    return imm_filter_numpy(z, tau, omega, q, r, p_switch, v0_std)


def imm_filter_numpy(z: np.ndarray, tau: np.ndarray, omega: float, q: float, r: float, p_switch: float,
                     v0_std: float = 30.0) -> IMMState:
    """:func:`imm_filter` as NumPy steps over all windows at once (:func:`imm_step`)."""
    rates, trans = turn_rates(omega), markov(p_switch)
    s = imm_init(z[:, 0], r, v0_std, len(rates))
    for k in range(1, z.shape[1]):
        s = imm_step(s, z[:, k], tau[:, k] - tau[:, k - 1], rates, q, r, trans)
    return s


def imm_predict(s: IMMState, tau_f: np.ndarray, omega: float, p_switch: float) -> np.ndarray:
    """Positions (M, H, 2) at ``tau_f`` (M, H) after the last update, h = 1..H reports ahead."""
    rates, trans = turn_rates(omega), markov(p_switch)
    out = np.empty(tau_f.shape + (2,))
    mu = s.mu
    for h in range(tau_f.shape[1]):
        mu = mu @ trans
        xf = np.einsum("mjab,mjb->mja", transition(rates, tau_f[:, h]), s.x)
        out[:, h] = np.einsum("mj,mjd->md", mu, xf[..., :2])
    return out


def imm_ct(z: np.ndarray, tau: np.ndarray, tau_f: np.ndarray, omega: float, q: float, r: float,
           p_switch: float, v0_std: float = 30.0) -> np.ndarray:
    """Filter each window (M, W, 2) and predict at ``tau_f`` (M, H): (M, H, 2)."""
    return imm_predict(imm_filter(z, tau, omega, q, r, p_switch, v0_std), tau_f, omega, p_switch)


class IMM(kinematics.MotionModel):
    """IMM of CV and CT(+-omega) horizontally, a CV Kalman filter vertically."""

    name = "imm"
    grid: ClassVar[dict] = {"q_h": [0.1, 0.5, 2.0, 10.0], "r_h": [3.0, 10.0],
                            "omega": [0.05, 0.1, 0.2], "p_switch": [0.05, 0.2],
                            "q_v": [0.01, 0.1, 1.0], "r_v": [1.0, 3.0, 10.0]}
    # horizontal noise (turn model at its first values), then the turn model, then the vertical:
    # at most 14 runs of the IMM and 9 of the vertical filter
    groups = (("q_h", "r_h"), ("omega", "p_switch"), ("q_v", "r_v"))

    def fit(self, X: np.ndarray, T: np.ndarray, Y: np.ndarray) -> IMM:
        """:meth:`MotionModel.fit`, each axis computed once per setting of that axis."""
        self._memo = {}   # only while fitting: every call sees the same windows
        try:
            return super().fit(X, T, Y)
        finally:
            del self._memo

    def _axis(self, key, compute):
        """``compute()``, memoised under ``key`` while fitting."""
        memo = getattr(self, "_memo", None)
        if memo is None:
            return compute()
        if key not in memo:
            memo[key] = compute()
        return memo[key]

    # the last prediction outside fitting, (key, positions): a live service asks twice for the same
    # windows (the IMM as an expert of the online mixture, and as the residual network's prior)
    _last: ClassVar[tuple] = (None, None)

    def _predict_local(self, P, tau, tau_f, **kw):
        p = {**self.params, **kw}
        if getattr(self, "_memo", None) is not None:
            return self._filter_and_predict(P, tau, tau_f, p)
        key = (tuple(sorted(p.items())), kinematics._digest(P, tau, tau_f))
        last = IMM._last
        if last[0] == key:
            return last[1].copy()
        out = self._filter_and_predict(P, tau, tau_f, p)
        IMM._last = (key, out)
        return out.copy()

    def _filter_and_predict(self, P, tau, tau_f, p):
        N = len(P)
        h = self._axis(("h", p["omega"], p["q_h"], p["r_h"], p["p_switch"]), lambda: imm_ct(
            P[..., :2], tau, tau_f, p["omega"], p["q_h"], p["r_h"], p["p_switch"]))
        v = self._axis(("v", p["q_v"], p["r_v"]), lambda: kinematics.kalman_cv(
            P[..., 2], tau, tau_f, np.full(N, p["q_v"]), np.full(N, p["r_v"])))
        return np.concatenate([h, v[..., None]], -1)
