r"""A learned predictor for the conflict horizon: positions 10-120 s ahead, as a residual over a motion prior.

The paper's networks predict the next two reports; a conflict probe needs a UAV's position half a minute
to two minutes ahead, where a survey lane ends, an orbit bends round and a delivery starts its descent.
Here a small network sees a long history -- :data:`HISTORY_S` seconds, enough for an orbit's arc or a lane's
length -- and corrects a motion prior (the IMM tracker, :mod:`.imm`) at fixed look-aheads :data:`LEADS`:

.. math:: \hat p(\tau_j) = p_{\text{prior}}(\tau_j) + R_\theta\, g\big(f(\text{history}),\, f(p_{\text{prior}})\big)_j

1. **local frame** (:func:`features`): every position relative to the last report, rotated so that the
   track's recent ground velocity points east (:math:`R_\theta`); a hovering track keeps the east axis;
2. **resampled history**: the reports interpolated on a fixed grid of lags 0, -4, ..., -120 s, with a mask
   where the track is younger than that (held at its first point), so that report rates of 1-5 s look alike;
3. **the prior**: the IMM on the last :data:`PRIOR_POINTS` reports, at every look-ahead, in the same frame;
4. **the network** :math:`g`: a multilayer perceptron on the standardised features (clipped at :data:`CLIP`
   standard deviations, so that a track unlike any in training cannot drive it far), giving the residual at
   each look-ahead (standardised per look-ahead); between look-aheads the residual is interpolated linearly
   (zero at 0 s) and held beyond the last.

Inference is NumPy (matrix products over every track at once, as the service runs in lockstep); training is
PyTorch (:func:`fit`). Only tracks with at least :data:`PRIOR_POINTS` reports are given to it
(``min_points``); :meth:`LookAhead.predict_at` takes windows of any length, a window padded at its start
with copies of its first report (as :meth:`.Tracks.windows` pads) predicts exactly as the unpadded one.
The training protocol (encounter-model training seeds, the bundled training flights, the choice on
validation encounters) is :mod:`rlstm_utils.encounters.lookahead_training`.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from . import kinematics
from .imm import IMM, imm_filter, markov, transition, turn_rates

LEADS = tuple(float(s) for s in range(10, 121, 10))     # look-aheads the network corrects, seconds
HISTORY_S, STEP_S = 120.0, 4.0                           # history it sees, and its grid step
LAGS = -np.arange(0.0, HISTORY_S + 1e-9, STEP_S)        # 0, -4, ..., -120 s
PRIOR_POINTS = 15                                         # reports the prior filters
WINDOW = 128                                              # reports a window may carry (120 s at 1 s)
HEADING_S = 8.0                                           # the velocity that sets the frame: over the last 8 s
FEATURES = 4 * len(LAGS) + 3 * len(LEADS) + 2
CLIP = 8.0                                                # standardised inputs are clipped to +-8


def _resample(P: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, W, 3) at times ``tau`` (N, W, increasing, last 0) interpolated at :data:`LAGS`: (N, G, 3) and
    the mask (N, G) of lags the window reaches; before its first report a track is held at its first point."""
    g = LAGS[::-1]                                           # increasing: -120 ... 0
    W = tau.shape[1]
    hi = np.clip((tau[:, :, None] < g[None, None, :]).sum(1), 1, W - 1)      # first report at or after g
    lo = hi - 1
    rows = np.arange(len(tau))[:, None]
    t0, t1 = tau[rows, lo], tau[rows, hi]
    dt = t1 - t0
    w = np.where(dt > 0, (g[None, :] - t0) / np.where(dt > 0, dt, 1.0), 1.0)
    w = np.clip(w, 0.0, 1.0)
    out = P[rows, lo] * (1 - w[..., None]) + P[rows, hi] * w[..., None]
    reach = g[None, :] >= tau[:, :1]
    out = np.where(reach[..., None], out, P[:, :1])
    return out[:, ::-1], reach[:, ::-1].astype(float)


def _rotation(H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos, sin (N,) of the frame's angle: the ground velocity over the last :data:`HEADING_S` s of the
    resampled history ``H`` (N, G, 3); east (angle 0) for a track slower than 0.5 m/s."""
    k = int(round(HEADING_S / STEP_S))
    v = (H[:, 0, :2] - H[:, k, :2]) / HEADING_S
    speed = np.hypot(v[:, 0], v[:, 1])
    slow = speed < 0.5
    c = np.where(slow, 1.0, v[:, 0] / np.where(slow, 1.0, speed))
    s = np.where(slow, 0.0, v[:, 1] / np.where(slow, 1.0, speed))
    return c, s


def rotate(V: np.ndarray, c: np.ndarray, s: np.ndarray, inverse: bool = False) -> np.ndarray:
    """ENU vectors (N, ..., 3) into the track's frame (east along its velocity), or back (``inverse``)."""
    shape = (len(c),) + (1,) * (V.ndim - 2)
    c, s = c.reshape(shape), (-s if not inverse else s).reshape(shape)
    x, y = V[..., 0], V[..., 1]
    return np.stack([c * x - s * y, s * x + c * y, V[..., 2]], -1)


def features(X: np.ndarray, T: np.ndarray, prior: IMM) -> tuple[np.ndarray, ...]:
    """The network's raw inputs (N, :data:`FEATURES`) for windows ``X`` (N, W, 3) lat/lon/alt at times ``T``;
    also the prior's ENU positions at :data:`LEADS` (N, J, 3), the frame (cos, sin) and the reference point.
    ``W`` >= :data:`PRIOR_POINTS`."""
    P, tau, ref = kinematics.to_local(np.asarray(X, float), np.asarray(T, float))
    x, base, c, s, _ = local_features(P, tau, prior)
    return x, base, c, s, ref


def prior_at(prior: IMM, P: np.ndarray, tau: np.ndarray, tau_f: np.ndarray) -> np.ndarray:
    """The prior's positions (N, H, 3) at ``tau_f`` (N, H) as the network was trained on it, whatever else is asked.

    The IMM on its own steps its mode probabilities once per column of ``tau_f`` (one Markov step per report
    ahead), so its prediction at 30 s moves with the times asked before it: the service asks the next two reports
    first, and at 120 s a row of seven look-aheads differs from the twelve the network was trained on. Here the
    modes are stepped by time instead, one step per :data:`LEADS` spacing (linear between steps, at least one), so
    that at :data:`LEADS` this is exactly the prior of :func:`local_features` and elsewhere the same function of
    time."""
    p = prior.params
    s = imm_filter(P[..., :2], tau, p["omega"], p["q_h"], p["r_h"], p["p_switch"])
    rates, trans = turn_rates(p["omega"]), markov(p["p_switch"])
    step = LEADS[1] - LEADS[0]
    k = np.maximum(tau_f / step, 1.0)
    most = int(np.ceil(k.max())) + 1
    mus = [s.mu]
    for _ in range(most):
        mus.append(mus[-1] @ trans)
    mus = np.stack(mus, 1)                                   # (N, K, modes): after 0, 1, ... steps
    k0 = np.floor(k).astype(int)
    w = (k - k0)[..., None]
    rows = np.arange(len(P))[:, None]
    mu = mus[rows, k0] * (1 - w) + mus[rows, k0 + 1] * w     # (N, H, modes)
    out = np.empty(tau_f.shape + (3,))
    for h in range(tau_f.shape[1]):
        xf = np.einsum("mjab,mjb->mja", transition(rates, tau_f[:, h]), s.x)
        out[:, h, :2] = np.einsum("mj,mjd->md", mu[:, h], xf[..., :2])
    out[..., 2] = kinematics.kalman_cv(P[..., 2], tau, tau_f, np.full(len(P), p["q_v"]), np.full(len(P), p["r_v"]))
    return out


def local_features(P: np.ndarray, tau: np.ndarray, prior: IMM, tau_f: np.ndarray | None = None):
    """:func:`features` of windows already in the local frame (``P`` ENU metres, ``tau`` seconds, both relative to
    the last report); with ``tau_f`` (N, H) also the prior at those times (:func:`prior_at`)."""
    H, mask = _resample(P, tau)
    leads = np.broadcast_to(np.asarray(LEADS), (len(P), len(LEADS)))
    Pp, tp = P[:, -PRIOR_POINTS:], tau[:, -PRIOR_POINTS:]
    base = prior._predict_local(Pp, tp, leads)
    extra = None if tau_f is None else prior_at(prior, Pp, tp, tau_f)
    c, s = _rotation(H)
    Hr, Br = rotate(H, c, s), rotate(base, c, s)
    interval = -tau[:, -PRIOR_POINTS] / (PRIOR_POINTS - 1)
    k = int(round(HEADING_S / STEP_S))
    speed = np.hypot(*(H[:, 0, :2] - H[:, k, :2]).T) / HEADING_S
    x = np.concatenate([Hr.reshape(len(P), -1), mask, Br.reshape(len(P), -1), interval[:, None], speed[:, None]], 1)
    return x, base, c, s, extra


@dataclass
class Net:
    """The multilayer perceptron's weights and the standardisation of its inputs and outputs (NumPy)."""

    weights: list                    # [(W (in, out), b (out,)), ...], ReLU between layers
    x_mean: np.ndarray
    x_std: np.ndarray
    y_std: np.ndarray                # (J * 3,) the residual's scale per look-ahead and axis
    info: dict = field(default_factory=dict)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        h = np.clip((x - self.x_mean) / self.x_std, -CLIP, CLIP)     # far outside the training data: held at the edge
        for k, (W, b) in enumerate(self.weights):
            h = h @ W + b
            if k < len(self.weights) - 1:
                np.maximum(h, 0.0, out=h)
        return h * self.y_std

    def digest(self) -> str:
        arrays = [a for wb in self.weights for a in wb] + [self.x_mean, self.x_std, self.y_std]
        return kinematics._digest(*[np.asarray(a, np.float64) for a in arrays]).hex()[:16]

    def save(self, path: Path) -> None:
        """Weights to ``path`` (.npz) and what they are to ``path`` with .json: written whole or not at all."""
        from ..core import paths

        arrays = {f"w{k}": W for k, (W, _) in enumerate(self.weights)}
        arrays |= {f"b{k}": b for k, (_, b) in enumerate(self.weights)}
        arrays |= dict(x_mean=self.x_mean, x_std=self.x_std, y_std=self.y_std)
        paths.write_atomic(Path(path), lambda tmp: np.savez(open(tmp, "wb"), **arrays))
        meta = {**self.info, "digest": self.digest(), "features": FEATURES, "leads": list(LEADS)}
        paths.write_atomic(Path(path).with_suffix(".json"), lambda tmp: tmp.write_text(json.dumps(meta, indent=1)))

    @classmethod
    def load(cls, path: Path) -> Net:
        from ..core.errors import DataError

        path = Path(path)
        meta = json.loads(path.with_suffix(".json").read_text())
        with np.load(path) as z:
            n = sum(1 for k in z.files if k.startswith("w"))
            net = cls([(z[f"w{k}"].astype(float), z[f"b{k}"].astype(float)) for k in range(n)],
                      z["x_mean"].astype(float), z["x_std"].astype(float), z["y_std"].astype(float), meta)
        if meta.get("features") != FEATURES or meta.get("leads") != list(LEADS) or meta.get("digest") != net.digest():
            raise DataError("weights made for other features or look-aheads, or damaged: delete them to retrain",
                            file=path)
        return net


class LookAhead:
    """The look-ahead network behind the service's predictor interface (:mod:`rlstm_utils.surveillance.predict`):
    ``predict_at(X, T, tau_f)`` for windows of at least :data:`PRIOR_POINTS` reports."""

    kind = "learned"
    window = WINDOW
    min_points = PRIOR_POINTS
    pads = True                      # takes windows padded with copies of their first report
    fallback = "imm"                 # the motion model for tracks too young for it: its prior

    def __init__(self, net: Net, prior: IMM | None = None, name: str = "lookahead"):
        self.net, self.prior, self.name = net, prior or IMM(), name

    def residual(self, X, T) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Prior (N, J, 3) and corrected positions (N, J, 3), ENU around each window's last report, at
        :data:`LEADS`; and the reference points."""
        x, base, c, s, ref = features(X, T, self.prior)
        r = self.net(x).reshape(len(x), len(LEADS), 3)
        return base, base + rotate(r, c, s, inverse=True), ref

    def predict_at(self, X: np.ndarray, T: np.ndarray, tau_f: np.ndarray) -> np.ndarray:
        return self.forward(X, T, tau_f)[0]

    def forward(self, X: np.ndarray, T: np.ndarray, tau_f: np.ndarray) -> tuple[np.ndarray, ...]:
        """:meth:`predict_at`'s positions, and the network's inputs and outputs they came from (what is built
        on the network, its spread, takes them from here rather than computing them again)."""
        X, T, tau_f = np.asarray(X, float), np.asarray(T, float), np.asarray(tau_f, float)
        if X.shape[1] < PRIOR_POINTS:
            raise ValueError(f"{self.name} needs windows of at least {PRIOR_POINTS} reports, not {X.shape[1]}")
        P, tau, ref = kinematics.to_local(X, T)
        x, base, c, s, prior = local_features(P, tau, self.prior, tau_f)
        out = self.net(x)
        r = rotate(out.reshape(len(x), len(LEADS), 3), c, s, inverse=True)
        knots = np.concatenate([[0.0], LEADS])
        d = np.concatenate([np.zeros((len(X), 1, 3)), r], 1)                      # the residual at the knots
        j = np.clip(np.searchsorted(knots, tau_f, side="right") - 1, 0, len(knots) - 2)
        w = np.clip((tau_f - knots[j]) / (knots[j + 1] - knots[j]), 0.0, 1.0)
        w = np.where(tau_f > knots[-1], 1.0, w)
        rows = np.arange(len(X))[:, None]
        dr = d[rows, j] * (1 - w[..., None]) + d[rows, j + 1] * w[..., None]
        return kinematics.to_geodetic(prior + dr, ref), x, out


def code_digest() -> str:
    """A digest of the code the features and the prior come from: cached weights are only reused for it."""
    here = Path(__file__).parent
    return hashlib.sha256(b"".join((here / f).read_bytes() for f in ("lookahead.py", "imm.py", "kinematics.py"))
                          ).hexdigest()[:12]


@dataclass(frozen=True)
class FitConfig:
    hidden: tuple = (256, 256)
    epochs: int = 20
    batch: int = 1024
    lr: float = 2e-3
    weight_decay: float = 1e-4
    seed: int = 0
    patience: int = 6                # epochs without a better validation error before stopping

    def to_dict(self) -> dict:
        return asdict(self)


def fit(x, y, scale, x_val, y_val, scale_val, cfg: FitConfig = FitConfig(), log=None) -> Net:
    """Train the perceptron on features ``x`` (n, F) for residual targets ``y`` (n, J, 3) in the track's frame
    (NaN where the flight ended before that look-ahead). The loss is the mean over look-aheads of the 3D
    error divided by ``scale`` (J,), the prior's mean error there, so that every look-ahead counts alike;
    training and validation samples are mirrored (north to south) as well. The epoch kept is the one with the
    least validation loss."""
    import torch

    torch.manual_seed(cfg.seed)
    x, y = _mirrored(x, y)
    x_val, y_val = _mirrored(x_val, y_val)
    x_mean, x_std = x.mean(0), np.maximum(x.std(0), 1.0)      # metres, seconds, m/s, masks: no spread below 1
    ok = np.isfinite(y)
    y_std = np.sqrt(np.nanmean(np.where(ok, y, np.nan) ** 2, 0)).reshape(-1) + 1e-6
    model = perceptron((x.shape[1], *cfg.hidden, y.shape[1] * 3))
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.epochs)

    def tensors(a, b):
        xs = torch.as_tensor(np.clip((a - x_mean) / x_std, -CLIP, CLIP), dtype=torch.float32)
        ok = torch.as_tensor(np.isfinite(b).all(-1))
        return xs, torch.as_tensor(np.nan_to_num(b), dtype=torch.float32), ok

    xt, yt, okt = tensors(x, y)
    xv, yv, okv = tensors(x_val, y_val)
    ys = torch.as_tensor(y_std, dtype=torch.float32).reshape(1, -1, 3)
    sc = torch.as_tensor(np.asarray(scale), dtype=torch.float32)

    def loss_of(xb, yb, okb):
        err = torch.linalg.vector_norm(model(xb).reshape(yb.shape) * ys - yb, dim=-1) / sc
        return (err * okb).sum() / okb.sum().clamp(min=1)

    gen = torch.Generator().manual_seed(cfg.seed)
    best, best_state, since = np.inf, None, 0
    for epoch in range(cfg.epochs):
        model.train()
        for idx in torch.randperm(len(xt), generator=gen).split(cfg.batch):
            opt.zero_grad()
            loss = loss_of(xt[idx], yt[idx], okt[idx])
            loss.backward()
            opt.step()
        sched.step()
        model.eval()
        with torch.no_grad():
            val = float(loss_of(xv, yv, okv))
        if log is not None:
            log(f"epoch {epoch + 1}: training loss {float(loss.detach()):.4f}, validation {val:.4f}")
        if val < best - 1e-5:
            best, since = val, 0
            best_state = {k: v.clone() for k, v in model.state_dict().items()}
        else:
            since += 1
            if since >= cfg.patience:
                break
    model.load_state_dict(best_state)
    return Net(numpy_weights(model), x_mean, x_std, y_std, {"fit": cfg.to_dict(), "validation_loss": best,
                                                "epochs_run": epoch + 1})


def perceptron(sizes):
    """A PyTorch perceptron of layers ``sizes`` (inputs, hidden..., outputs), ReLU between layers."""
    import torch

    layers = []
    for k in range(len(sizes) - 1):
        layers.append(torch.nn.Linear(sizes[k], sizes[k + 1]))
        if k < len(sizes) - 2:
            layers.append(torch.nn.ReLU())
    return torch.nn.Sequential(*layers)


def numpy_weights(model) -> list:
    """A :func:`perceptron`'s weights as :class:`Net` takes them: [(W (in, out), b (out,)), ...]."""
    import torch

    lin = [m for m in model if isinstance(m, torch.nn.Linear)]
    return [(m.weight.detach().double().numpy().T.copy(), m.bias.detach().double().numpy().copy()) for m in lin]


def _mirrored(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Samples and their mirror images (the track's frame flipped left to right: every y coordinate negated)."""
    G, J = len(LAGS), len(LEADS)
    xm = x.copy()
    xm[:, 1:3 * G:3] *= -1                                   # history y
    start = 4 * G
    xm[:, start + 1:start + 3 * J:3] *= -1                  # prior y
    ym = y.copy()
    ym[..., 1] *= -1
    return np.concatenate([x, xm]), np.concatenate([y, ym])


__all__ = ["FEATURES", "HISTORY_S", "LAGS", "LEADS", "PRIOR_POINTS", "WINDOW", "FitConfig", "LookAhead", "Net",
           "code_digest", "features", "fit", "local_features", "numpy_weights", "perceptron", "prior_at", "rotate"]
