r"""The paper's networks, written out as equations, with an ensemble dimension.

Every model holds ``E`` independent copies. All weights live in one flat
parameter ``flat`` of shape ``(E, P)``; each named weight is a view into it
(so one optimiser step updates every copy, and :mod:`rlstm_utils.learning.fast` can
write gradients straight into ``flat.grad``). Shapes:

* input  ``X``: ``(E, B, window, 3)`` -- B windows per copy, normalised lat, lon, alt
* output ``y_hat``: ``(E, B, horizon, 3)``

With ``E = 1`` a model is just the model. The recurrent cells follow
PyTorch's gate order and equations, so weights copied from ``torch.nn.RNN``
/ ``torch.nn.LSTM`` give the same outputs (see ``tests/test_models.py``):

.. math::
   i_t &= \sigma(W_{ii} x_t + b_{ii} + W_{hi} h_{t-1} + b_{hi}) \\
   f_t &= \sigma(W_{if} x_t + b_{if} + W_{hf} h_{t-1} + b_{hf}) \\
   g_t &= \tanh(W_{ig} x_t + b_{ig} + W_{hg} h_{t-1} + b_{hg}) \\
   o_t &= \sigma(W_{io} x_t + b_{io} + W_{ho} h_{t-1} + b_{ho}) \\
   c_t &= f_t \odot c_{t-1} + i_t \odot g_t, \qquad h_t = o_t \odot \tanh(c_t)
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from ..core.config import ARCHS  # defined with the settings: checking them needs no torch


def _bmm_t(x, w):
    """x (E, B, in) times w (E, out, in) transposed -> (E, B, out)."""
    return torch.bmm(x, w.transpose(1, 2))


class Ensemble(nn.Module):
    """E independent copies of one architecture, weights in ``flat`` (E, P)."""

    arch = ""

    def __init__(self, n_copies: int = 1, window: int = 15, horizon: int = 2,
                 n_features: int = 3, hidden: int = 16, seeds=None):
        super().__init__()
        self.window, self.horizon, self.n_features, self.hidden = window, horizon, n_features, hidden
        self.spec = self.param_spec()
        self.offsets, p = {}, 0
        for name, shape, _ in self.spec:
            self.offsets[name] = (p, shape)
            p += math.prod(shape)
        self.flat = nn.Parameter(torch.empty(n_copies, p))
        self.reset_parameters(seeds if seeds is not None else range(n_copies))

    # -- parameters ---------------------------------------------------------
    def param_spec(self):
        """List of (name, shape, init_bound) for one copy."""
        raise NotImplementedError

    @property
    def n_copies(self) -> int:
        return self.flat.shape[0]

    def p(self, name: str) -> torch.Tensor:
        """The (E, *shape) view of a named weight."""
        start, shape = self.offsets[name]
        return self.flat[:, start:start + math.prod(shape)].view(-1, *shape)

    def reset_parameters(self, seeds) -> None:
        """PyTorch's default uniform initialisation, copy k drawn from ``seeds[k]``."""
        seeds = list(seeds)
        with torch.no_grad():
            for k, seed in enumerate(seeds):
                g = torch.Generator().manual_seed(int(seed))
                for name, shape, bound in self.spec:
                    start, _ = self.offsets[name]
                    n = math.prod(shape)
                    self.flat[k, start:start + n] = (torch.rand(n, generator=g) * 2 - 1) * bound

    def select(self, idx) -> Ensemble:
        """A new ensemble holding copies ``idx`` (a copy of their weights)."""
        new = self.__class__.__new__(self.__class__)
        nn.Module.__init__(new)
        new.__dict__.update({k: v for k, v in self.__dict__.items() if not k.startswith("_")})
        new.flat = nn.Parameter(self.flat.detach()[torch.as_tensor(idx)].clone())
        return new

    def config(self) -> dict:
        return dict(arch=self.arch, window=self.window, horizon=self.horizon,
                    n_features=self.n_features, hidden=self.hidden, n_copies=self.n_copies)

    def _head(self, h):
        y = torch.baddbmm(self.p("fc_b").unsqueeze(1), h, self.p("fc_w").transpose(1, 2))
        return y.view(y.shape[0], y.shape[1], self.horizon, self.n_features)

    def _fc_spec(self, n_in):
        b = 1 / math.sqrt(n_in)
        out = self.horizon * self.n_features
        return [("fc_w", (out, n_in), b), ("fc_b", (out,), b)]


class MLP(Ensemble):
    """Three fully connected hidden layers of 100 (ReLU), then a linear output."""

    arch = "mlp"
    width = 100

    def param_spec(self):
        n_in, w, spec = self.window * self.n_features, self.width, []
        for k, (a, b) in enumerate([(n_in, w), (w, w), (w, w)]):
            spec += [(f"l{k}_w", (b, a), 1 / math.sqrt(a)), (f"l{k}_b", (b,), 1 / math.sqrt(a))]
        return spec + self._fc_spec(w)

    def forward(self, X):
        E, B = X.shape[:2]
        h = X.reshape(E, B, -1)
        for k in range(3):
            h = torch.relu(torch.baddbmm(self.p(f"l{k}_b").unsqueeze(1), h,
                                         self.p(f"l{k}_w").transpose(1, 2)))
        return self._head(h)


def rnn_cell(x_t, h, w_ih, w_hh, b_ih, b_hh):
    r"""Elman cell: :math:`h_t = \tanh(W_{ih} x_t + b_{ih} + W_{hh} h_{t-1} + b_{hh})`."""
    return torch.tanh(_bmm_t(x_t, w_ih) + b_ih.unsqueeze(1) + _bmm_t(h, w_hh) + b_hh.unsqueeze(1))


def lstm_cell(x_t, h, c, w_ih, w_hh, b_ih, b_hh):
    """One LSTM step (module docstring's equations); returns (h_t, c_t)."""
    gates = _bmm_t(x_t, w_ih) + b_ih.unsqueeze(1) + _bmm_t(h, w_hh) + b_hh.unsqueeze(1)
    i, f, g, o = gates.chunk(4, dim=-1)
    i, f, g, o = torch.sigmoid(i), torch.sigmoid(f), torch.tanh(g), torch.sigmoid(o)
    c = f * c + i * g
    return o * torch.tanh(c), c


class RNN(Ensemble):
    """One recurrent layer (hidden 16, tanh), then a fully connected layer."""

    arch = "rnn"

    def param_spec(self):
        H, b = self.hidden, 1 / math.sqrt(self.hidden)
        return [("w_ih", (H, self.n_features), b), ("w_hh", (H, H), b),
                ("b_ih", (H,), b), ("b_hh", (H,), b)] + self._fc_spec(H)

    def forward(self, X):
        E, B = X.shape[:2]
        h = X.new_zeros(E, B, self.hidden)
        w = [self.p(n) for n in ("w_ih", "w_hh", "b_ih", "b_hh")]
        for t in range(X.shape[2]):
            h = rnn_cell(X[:, :, t], h, *w)
        return self._head(h)


def _lstm_spec(H, n_in, suffix=""):
    b = 1 / math.sqrt(H)
    return [(f"w_ih{suffix}", (4 * H, n_in), b), (f"w_hh{suffix}", (4 * H, H), b),
            (f"b_ih{suffix}", (4 * H,), b), (f"b_hh{suffix}", (4 * H,), b)]


class LSTM(Ensemble):
    """One LSTM layer (hidden 16), then a fully connected layer on the last h."""

    arch = "lstm"

    def param_spec(self):
        return _lstm_spec(self.hidden, self.n_features) + self._fc_spec(self.hidden)

    def run(self, X, suffix=""):
        """The LSTM over the window; returns the last hidden state (E, B, H)."""
        E, B = X.shape[:2]
        h = c = X.new_zeros(E, B, self.hidden)
        w = [self.p(n + suffix) for n in ("w_ih", "w_hh", "b_ih", "b_hh")]
        for t in range(X.shape[2]):
            h, c = lstm_cell(X[:, :, t], h, c, *w)
        return h

    def forward(self, X):
        return self._head(self.run(X))


class BiLSTM(LSTM):
    """A forward and a backward LSTM (hidden 16 each); the head sees both final states."""

    arch = "bilstm"

    def param_spec(self):
        H, I = self.hidden, self.n_features
        return _lstm_spec(H, I) + _lstm_spec(H, I, "_rev") + self._fc_spec(2 * H)

    def forward(self, X):
        h = torch.cat([self.run(X), self.run(X.flip(2), "_rev")], dim=-1)
        return self._head(h)


MODELS = {m.arch: m for m in (MLP, RNN, LSTM, BiLSTM)}


def build(arch: str, n_copies: int = 1, seeds=None, **kw) -> Ensemble:
    """``build("lstm", n_copies=10, window=15)``."""
    if arch not in MODELS:
        raise ValueError(f"unknown architecture {arch!r}; choose from {ARCHS}")
    return MODELS[arch](n_copies=n_copies, seeds=seeds, **kw)


def alpha(y_hat, y):
    r"""Loss :math:`\alpha` of eq. (12) per copy: mean of squared errors over the
    points and the three normalised coordinates, shape (E,)."""
    return ((y_hat - y) ** 2).flatten(1).mean(1)


def predict(model: Ensemble, X, chunk: int = 4096) -> np.ndarray:
    """Forward without gradients, in chunks of windows.

    ``X``: (E, N, W, 3), or (N, W, 3) to give every copy the same windows.
    """
    X = torch.as_tensor(np.asarray(X, np.float32) if not torch.is_tensor(X) else X, dtype=torch.float32)
    if X.dim() == 3:
        X = X.expand(model.n_copies, *X.shape)
    # one window per copy: on some CPUs (torch's AVX2 MKL path) a batched product with one row per copy
    # rounds by the copy's position in the ensemble; with two rows it does not, so a copy's prediction
    # never depends on which other copies share the call (tests/test_models.py)
    single = X.shape[1] == 1
    if single:
        X = torch.cat([X, X], 1)
    with torch.no_grad():
        outs = [model(X[:, i:i + chunk]) for i in range(0, X.shape[1], chunk)]
        if not outs:                          # no windows (a flight too short): an empty answer
            outs = [model(X[:, :0].new_zeros((X.shape[0], 1) + tuple(X.shape[2:])))[:, :0]]
    out = torch.cat(outs, 1)
    return (out[:, :1] if single else out).numpy()
