r"""The look-ahead network's own spread: a quantile network over what it sees and what it predicts.

Every other predictor's spread is a line fit's residuals (:func:`rlstm_utils.surveillance.uncertainty.track_scale`)
times a factor, and a
line fit looks the same on a straight leg that goes on and on one about to turn or climb: such spreads cover 90 %
overall by over-covering straight flight and under-covering turns. Here a second perceptron sees the network's
162 inputs and its 36 outputs and gives, at each look-ahead :math:`\tau_j` of :data:`.lookahead_training.LEADS`, the
:math:`\ell`-quantile of the network's horizontal and vertical error (quantile regression, Koenker & Bassett),
fitted by the pinball loss on the log error

.. math:: L_\ell(r) = \max(\ell\, r,\ (\ell - 1)\, r), \qquad r = \log e - \log \hat q_j(x)

(the quantile of :math:`\log e` is the log of the quantile, so the log only evens the loss across metres and
hundreds of metres). The quantile it gives is the track's *scale*; split-conformal factors :math:`c_j`, the
:math:`\ell`-quantile of :math:`e / \hat q_j` on flights it was not fitted on (conformalised quantile regression,
Romano et al. 2019, in its multiplicative form), make :math:`c_j \hat q_j` cover :math:`\ell` overall; conditioning
on the window is what lets a hover, an orbit and a transit each be covered. The factors are a
:class:`rlstm_utils.surveillance.uncertainty.Spread`, so the probe turns scale and factor into Gaussians as for every
predictor.

* **Fitted on** the network's own training flights (:mod:`.lookahead_training`: encounter-model seeds 1000-1089 and the
  bundled training flights, mirrored), on the network's errors there (3 % below those on flights it did not see);
* **calibrated on** its early-stopping seeds 1090-1099 (never the validation or test encounters);
* **shipped** beside the network (``predictors/weights/lookahead_spread.npz``, made by
  ``python -m rlstm_utils.encounters.lookahead_spread``), used only for the network weights and the code that
  made it, else fitted once into the user's cache (about 3 minutes).
"""
from __future__ import annotations

import hashlib
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..predictors import kinematics
from ..predictors import lookahead as la
from ..surveillance.conflicts import calibrate_radius
from ..surveillance.uncertainty import FLOOR_H_M, FLOOR_V_M, Spread
from . import lookahead_training as sl

log = logging.getLogger(__name__)
LEVEL = 0.9
J = len(la.LEADS)
SHIPPED = Path(__file__).parents[1] / "predictors" / "weights" / "lookahead_spread.npz"


@dataclass(frozen=True)
class SpreadFit(la.FitConfig):
    """The network's training settings, smaller and shorter, for the quantile at ``level`` (``patience`` unused:
    a fixed number of epochs)."""

    hidden: tuple = (128, 128)
    epochs: int = 12
    level: float = LEVEL


class LookAheadWithSpread(la.LookAhead):
    """The look-ahead network with its own spread: :meth:`scale` per track and look-ahead, :attr:`spread` the
    calibrated factors (what :func:`rlstm_utils.surveillance.cli.spread_for` returns for it instead of calibrating a
    line fit's)."""

    def __init__(self, net: la.Net, prior, quantile: QuantileNet, spread: Spread, name: str = "lookahead"):
        super().__init__(net, prior, name)
        self.quantile, self.spread = quantile, spread
        self._last = (None, None)           # (digest of the windows and times, their scales) of the last prediction

    def predict_at(self, X: np.ndarray, T: np.ndarray, tau_f: np.ndarray) -> np.ndarray:
        """:meth:`.LookAhead.predict_at`, keeping the scales of the same windows for :meth:`scale` (the service
        asks for both: one pass of the network's features serves them)."""
        X, T, tau_f = np.asarray(X, float), np.asarray(T, float), np.asarray(tau_f, float)
        pos, x, out = self.forward(X, T, tau_f)
        self._last = (kinematics._digest(X, T, tau_f), self._scales(x, out, tau_f))
        return pos

    def scale(self, X: np.ndarray, T: np.ndarray, tau_f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scales (N, H) horizontal and vertical, metres, at ``tau_f`` (N, H) seconds after the last report of
        windows ``X`` (N, W, 3) at times ``T``: the quantile network at the look-aheads, linear between them
        from the reports' noise at 0 s, held beyond the last."""
        X, T, tau_f = np.asarray(X, float), np.asarray(T, float), np.asarray(tau_f, float)
        key, scales = self._last
        if key is not None and key == kinematics._digest(X, T, tau_f):
            return scales[0].copy(), scales[1].copy()
        x = la.features(X, T, self.prior)[0]
        return self._scales(x, self.net(x), tau_f)

    def _scales(self, x: np.ndarray, out: np.ndarray, tau_f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = self.quantile(np.concatenate([x, out], 1))
        knots = np.concatenate([[0.0], la.LEADS])
        h, v = (_interp_rows(knots, np.concatenate([np.full((len(x), 1), floor), part], 1), tau_f)
                for floor, part in ((FLOOR_H_M, q[:, :J]), (FLOOR_V_M, q[:, J:])))
        return h, v


def _interp_rows(knots: np.ndarray, vals: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Each row of ``vals`` (N, K) at knots (K,) linearly interpolated at that row's times ``t`` (N, H), held
    outside."""
    j = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(knots) - 2)
    w = np.clip((t - knots[j]) / (knots[j + 1] - knots[j]), 0.0, 1.0)
    rows = np.arange(len(vals))[:, None]
    return vals[rows, j] * (1 - w) + vals[rows, j + 1] * w


def inputs(net: la.Net, x: np.ndarray) -> np.ndarray:
    """What the quantile network sees: the look-ahead network's inputs and its outputs (as :meth:`_scales`)."""
    return np.concatenate([x, net(x)], 1)


def errors(net: la.Net, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The network's errors (n, 2J): horizontal at each look-ahead, then vertical (NaN past a flight's end)."""
    d = net(x).reshape(y.shape) - y
    return np.concatenate([np.hypot(d[..., 0], d[..., 1]), np.abs(d[..., 2])], 1)


class QuantileNet(la.Net):
    """The quantile perceptron: its outputs are log metres, it gives metres (n, 2J)."""

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.exp(np.clip(super().__call__(x), -3.0, 12.0))


def fit_quantile(x: np.ndarray, e: np.ndarray, cfg: SpreadFit = SpreadFit(), log_fn=None) -> QuantileNet:
    """A perceptron from inputs ``x`` (n, F) to the log ``cfg.level``-quantile of errors ``e`` (n, 2J) (NaN: not
    scored), by the pinball loss; a fixed number of epochs (set once, not searched). NumPy weights."""
    import torch

    torch.manual_seed(cfg.seed)
    x_mean, x_std = x.mean(0), np.maximum(x.std(0), 1.0)
    xt = torch.as_tensor(np.clip((x - x_mean) / x_std, -la.CLIP, la.CLIP), dtype=torch.float32)
    ok = torch.as_tensor(np.isfinite(e))
    yt = torch.as_tensor(np.log(np.maximum(np.nan_to_num(e, nan=1.0), 0.5)), dtype=torch.float32)
    model = la.perceptron((x.shape[1], *cfg.hidden, e.shape[1]))
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.epochs)
    gen = torch.Generator().manual_seed(cfg.seed)
    for epoch in range(cfg.epochs):
        total = 0.0
        for idx in torch.randperm(len(xt), generator=gen).split(cfg.batch):
            opt.zero_grad()
            r = yt[idx] - model(xt[idx])
            loss = (torch.maximum(cfg.level * r, (cfg.level - 1) * r) * ok[idx]).sum() / ok[idx].sum().clamp(min=1)
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        sched.step()
        if log_fn is not None:
            log_fn(f"spread epoch {epoch + 1}: pinball loss {total / len(xt):.4f}")
    return QuantileNet(la.numpy_weights(model), x_mean, x_std, np.ones(e.shape[1]), {"fit": cfg.to_dict()})


def calibrate(predictor: la.LookAhead, quantile: QuantileNet, x: np.ndarray, y: np.ndarray,
              level: float = LEVEL) -> Spread:
    """Split-conformal factors (the ``level`` quantile of error / scale) at each look-ahead on samples ``x``, ``y``
    the quantile network was not fitted on."""
    e = errors(predictor.net, x, y)
    s = e / quantile(inputs(predictor.net, x))
    f = calibrate_radius(s, level)
    return Spread(lags=tuple(la.LEADS), horizontal=tuple(f[:J].tolist()), vertical=tuple(f[J:].tolist()),
                  level=level, predictor=predictor.name)


def code_digest() -> str:
    return hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:12]


def key_for(predictor: la.LookAhead, cfg: SpreadFit) -> str:
    """What the spread depends on: the network's weights, this code, the fit's settings and the protocol's data."""
    text = f"{predictor.net.digest()}|{code_digest()}|{sorted(cfg.to_dict().items())}|{sl.cache_key(sl.Protocol())}"
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def fit(predictor: la.LookAhead, cfg: SpreadFit = SpreadFit(), protocol=None, log_fn=None) -> LookAheadWithSpread:
    """Fit and calibrate ``predictor``'s spread by ``protocol`` (:class:`.lookahead_training.Protocol`: its
    training flights to fit, its early-stopping flights to calibrate)."""
    import pandas as pd

    protocol = protocol or sl.Protocol()
    t0 = time.perf_counter()
    parts = [sl.encounter_flights(protocol.train_seeds, protocol.per_seed, protocol.exclude_patterns)]
    if protocol.bundled:
        from ..studies import default_model

        parts.append(default_model.default_training_data()[0])
    x, y, _ = sl.samples(pd.concat(parts, ignore_index=True), predictor.prior)
    x, y = la._mirrored(x, y)
    e = errors(predictor.net, x, y)
    xq = inputs(predictor.net, x)
    del x, y
    xc, yc, _ = sl.samples(sl.encounter_flights(protocol.stop_seeds, protocol.per_seed, protocol.exclude_patterns),
                           predictor.prior)
    t1 = time.perf_counter()
    quantile = fit_quantile(xq, e, cfg, log_fn)
    spread = calibrate(predictor, quantile, xc, yc, cfg.level)
    quantile.info.update(samples=len(xq), calibration_samples=len(xc), spread=spread.to_dict(),
                         for_weights=predictor.net.digest(), key=key_for(predictor, cfg),
                         prepare_s=round(t1 - t0, 1), fit_s=round(time.perf_counter() - t1, 1),
                         sources=dict(fit=dict(seeds=[min(protocol.train_seeds), max(protocol.train_seeds)],
                                               bundled=protocol.bundled, mirrored=True),
                                      calibration=dict(seeds=list(protocol.stop_seeds))))
    return LookAheadWithSpread(predictor.net, predictor.prior, quantile, spread, predictor.name)


def attach(predictor: la.LookAhead, cfg: SpreadFit = SpreadFit()) -> LookAheadWithSpread:
    """``predictor`` with its spread: the shipped one when made for these weights and this code, else from the
    user's cache, else fitted now (about 3 minutes) and cached."""
    key = key_for(predictor, cfg)
    if SHIPPED.exists():
        q = QuantileNet.load(SHIPPED)
        if q.info.get("key") == key:
            return _with(predictor, q)
        log.warning("the shipped look-ahead spread was made for other weights or code: using the user's cache")
    from ..core import paths
    from ..studies.default_model import training_lock

    cached = paths.cache_dir() / f"lookahead-spread-{key}" / "spread.npz"
    with training_lock(cached.parent):         # two processes at first use: one fits, the other waits and loads
        if not cached.exists():
            log.warning("fitting the look-ahead network's spread (first use, ~3 min; cached in %s)", cached.parent)
            cached.parent.mkdir(parents=True, exist_ok=True)
            fit(predictor, cfg, log_fn=log.info).quantile.save(cached)
        return _with(predictor, QuantileNet.load(cached))


def _with(predictor: la.LookAhead, q: QuantileNet) -> LookAheadWithSpread:
    return LookAheadWithSpread(predictor.net, predictor.prior, q, Spread.from_dict(q.info["spread"]), predictor.name)


def load_default() -> LookAheadWithSpread:
    """The shipped look-ahead network (:func:`.lookahead_training.load_default`) with its spread: what
    ``follow --learned lookahead`` runs."""
    return attach(sl.load_default())


def main(argv=None) -> None:
    """Fit the shipped network's spread and write it beside the network's weights, with where it came from."""
    import argparse

    from ..core import provenance

    ap = argparse.ArgumentParser(description="fit the look-ahead network's spread and write the shipped weights")
    ap.add_argument("--out", type=Path, default=SHIPPED)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    base = sl.load_default()
    out = fit(base, log_fn=log.info)
    version = provenance.code_version()
    out.quantile.info.update(commit=version["commit"], date=version["date"], machine=version["machine"])
    out.quantile.save(args.out)
    log.info("wrote %s: conformal factors %s (horizontal) %s (vertical) at %s s", args.out,
             [round(v, 2) for v in out.spread.horizontal], [round(v, 2) for v in out.spread.vertical], list(la.LEADS))


__all__ = ["LEVEL", "SHIPPED", "LookAheadWithSpread", "SpreadFit", "attach", "calibrate", "errors", "fit",
           "fit_quantile", "inputs", "load_default", "main", "QuantileNet"]

if __name__ == "__main__":
    main()
