"""The fast path: hand-written forward and backward passes, and Adam on ``flat``.

Autograd records every small operation of a 15-step recurrence and replays
it backwards; for models this small that bookkeeping costs more than the
arithmetic. Here the backward pass through time is written out once per cell
(the chain rule of the equations in :mod:`rlstm_utils.learning.models`), the four
gates share one matrix product, the input projection of all time steps is a
single batched product, and the weight gradients are accumulated with one
product over all steps at the end. ``tests/test_fast.py`` checks every
gradient against autograd on the reference models.

:func:`loss_and_grad` fills ``model.flat.grad`` and returns the per-copy loss.
"""
from __future__ import annotations

import math

import torch

from .models import Ensemble


def _lstm_forward(X, w_ih, w_hh, b):
    """X (E, B, T, I). Returns the last h and the saved tensors for backward."""
    E, B, T, _ = X.shape
    H = w_hh.shape[2]
    xp = torch.baddbmm(b.unsqueeze(1), X.reshape(E, B * T, -1), w_ih.transpose(1, 2))
    xp = xp.view(E, B, T, 4 * H)
    acts = X.new_empty(T, E, B, 4 * H)   # i, f, g, o after their nonlinearity
    cs = X.new_empty(T + 1, E, B, H)     # c_0 .. c_T
    hs = X.new_empty(T + 1, E, B, H)     # h_0 .. h_T
    tcs = X.new_empty(T, E, B, H)        # tanh(c_t)
    cs[0].zero_()
    hs[0].zero_()
    w_hh_t = w_hh.transpose(1, 2)
    for t in range(T):
        gates = torch.baddbmm(xp[:, :, t], hs[t], w_hh_t)
        a = acts[t]
        torch.sigmoid(gates, out=a)
        torch.tanh(gates[..., 2 * H:3 * H], out=a[..., 2 * H:3 * H])
        i, f, g, o = a[..., :H], a[..., H:2 * H], a[..., 2 * H:3 * H], a[..., 3 * H:]
        c = cs[t + 1]
        torch.mul(f, cs[t], out=c)
        c.addcmul_(i, g)
        torch.tanh(c, out=tcs[t])
        torch.mul(o, tcs[t], out=hs[t + 1])
    return hs[T], (X, w_hh, acts, cs, hs, tcs)


def _lstm_backward(dh, saved):
    """Backpropagation through time. Returns grads of (w_ih, w_hh, b)."""
    X, w_hh, acts, cs, hs, tcs = saved
    T, E, B, G = acts.shape
    H = G // 4
    dgates = X.new_empty(T, E, B, G)
    dc = torch.zeros_like(dh)
    for t in reversed(range(T)):
        a, tc = acts[t], tcs[t]
        i, f, g, o = a[..., :H], a[..., H:2 * H], a[..., 2 * H:3 * H], a[..., 3 * H:]
        d = dgates[t]
        # h = o * tanh(c):  do = dh * tanh(c);  dc += dh * o * (1 - tanh(c)^2)
        dtc = dh * o
        dc.addcmul_(dtc, 1 - tc * tc)
        torch.mul(dh, tc, out=d[..., 3 * H:])
        # c = f * c_prev + i * g
        torch.mul(dc, g, out=d[..., :H])
        torch.mul(dc, cs[t], out=d[..., H:2 * H])
        torch.mul(dc, i, out=d[..., 2 * H:3 * H])
        # through the nonlinearities: sigmoid' = s(1-s), tanh' = 1-g^2
        deriv = a * (1 - a)
        deriv[..., 2 * H:3 * H] = 1 - g * g
        d.mul_(deriv)
        dc.mul_(f)
        dh = torch.bmm(d, w_hh)
    dG = dgates.permute(1, 2, 0, 3).reshape(E, B * T, G)
    h_prev = hs[:T].permute(1, 2, 0, 3).reshape(E, B * T, H)
    d_w_hh = torch.bmm(dG.transpose(1, 2), h_prev)
    d_w_ih = torch.bmm(dG.transpose(1, 2), X.reshape(E, B * T, -1))
    return d_w_ih, d_w_hh, dG.sum(1)


def _rnn_forward(X, w_ih, w_hh, b):
    E, B, T, _ = X.shape
    H = w_hh.shape[2]
    xp = torch.baddbmm(b.unsqueeze(1), X.reshape(E, B * T, -1), w_ih.transpose(1, 2)).view(E, B, T, H)
    hs = X.new_empty(T + 1, E, B, H)
    hs[0].zero_()
    w_hh_t = w_hh.transpose(1, 2)
    for t in range(T):
        torch.tanh(torch.baddbmm(xp[:, :, t], hs[t], w_hh_t), out=hs[t + 1])
    return hs[T], (X, w_hh, hs)


def _rnn_backward(dh, saved):
    X, w_hh, hs = saved
    T1, E, B, H = hs.shape
    T = T1 - 1
    dpre = X.new_empty(T, E, B, H)
    for t in reversed(range(T)):
        h = hs[t + 1]
        torch.mul(dh, 1 - h * h, out=dpre[t])
        dh = torch.bmm(dpre[t], w_hh)
    dP = dpre.permute(1, 2, 0, 3).reshape(E, B * T, H)
    h_prev = hs[:T].permute(1, 2, 0, 3).reshape(E, B * T, H)
    return (torch.bmm(dP.transpose(1, 2), X.reshape(E, B * T, -1)),
            torch.bmm(dP.transpose(1, 2), h_prev), dP.sum(1))


def _head(model, h, Y, grad):
    """Linear head + loss alpha; returns (loss per copy, dh)."""
    E, B = h.shape[:2]
    w, b = model.p("fc_w"), model.p("fc_b")
    y = torch.baddbmm(b.unsqueeze(1), h, w.transpose(1, 2))
    r = y - Y.reshape(E, B, -1)
    n = r.shape[1] * r.shape[2]
    loss = (r * r).sum((1, 2)) / n
    dy = r * (2.0 / n)
    grad["fc_w"].copy_(torch.bmm(dy.transpose(1, 2), h))
    grad["fc_b"].copy_(dy.sum(1))
    return loss, torch.bmm(dy, w)


def _grad_views(model):
    g = model.flat.grad
    return {name: g[:, s:s + math.prod(shape)].view(-1, *shape)
            for name, (s, shape) in model.offsets.items()}


def _recurrent(model, X, Y, grad, suffixes, fwd, bwd):
    hs, saved = [], []
    for sfx in suffixes:
        Xs = X.flip(2) if sfx == "_rev" else X
        b = model.p("b_ih" + sfx) + model.p("b_hh" + sfx)
        h, s = fwd(Xs, model.p("w_ih" + sfx), model.p("w_hh" + sfx), b)
        hs.append(h)
        saved.append(s)
    loss, dh = _head(model, torch.cat(hs, -1) if len(hs) > 1 else hs[0], Y, grad)
    H = model.hidden
    for k, sfx in enumerate(suffixes):
        d_ih, d_hh, d_b = bwd(dh[..., k * H:(k + 1) * H], saved[k])
        grad["w_ih" + sfx].copy_(d_ih)
        grad["w_hh" + sfx].copy_(d_hh)
        grad["b_ih" + sfx].copy_(d_b)
        grad["b_hh" + sfx].copy_(d_b)
    return loss


def _mlp(model, X, Y, grad):
    E, B = X.shape[:2]
    acts = [X.reshape(E, B, -1)]
    for k in range(3):
        z = torch.baddbmm(model.p(f"l{k}_b").unsqueeze(1), acts[-1], model.p(f"l{k}_w").transpose(1, 2))
        acts.append(torch.relu(z))
    loss, dh = _head(model, acts[-1], Y, grad)
    for k in reversed(range(3)):
        dz = dh * (acts[k + 1] > 0)
        grad[f"l{k}_w"].copy_(torch.bmm(dz.transpose(1, 2), acts[k]))
        grad[f"l{k}_b"].copy_(dz.sum(1))
        dh = torch.bmm(dz, model.p(f"l{k}_w"))
    return loss


def loss_and_grad(model: Ensemble, X: torch.Tensor, Y: torch.Tensor) -> torch.Tensor:
    """Loss alpha (eq. 12) per copy; gradients written to ``model.flat.grad``.

    ``X`` (E, B, window, 3), ``Y`` (E, B, horizon, 3). Equals
    ``alpha(model(X), Y).sum().backward()`` (checked in the tests), faster.
    """
    if model.flat.grad is None:
        model.flat.grad = torch.zeros_like(model.flat)
    grad = _grad_views(model)
    with torch.no_grad():
        if model.arch == "lstm":
            return _recurrent(model, X, Y, grad, [""], _lstm_forward, _lstm_backward)
        if model.arch == "bilstm":
            return _recurrent(model, X, Y, grad, ["", "_rev"], _lstm_forward, _lstm_backward)
        if model.arch == "rnn":
            return _recurrent(model, X, Y, grad, [""], _rnn_forward, _rnn_backward)
        if model.arch == "mlp":
            return _mlp(model, X, Y, grad)
    raise ValueError(f"no fast path for {model.arch!r}")


def autograd_loss_and_grad(model: Ensemble, X, Y) -> torch.Tensor:
    """The reference: autograd through the readable cells of :mod:`models`."""
    from .models import alpha

    model.flat.grad = None
    loss = alpha(model(X), Y)
    loss.sum().backward()
    return loss.detach()


class FlatAdam:
    """Adam (Kingma & Ba) on one (E, P) tensor: E independent Adams in one step.

    Adam is elementwise, so stacking copies changes nothing for any copy.
    Matches ``torch.optim.Adam`` with default betas and eps (tested).
    """

    def __init__(self, param: torch.Tensor, lr: float = 0.01, betas=(0.9, 0.999), eps: float = 1e-8):
        self.param, self.lr, self.betas, self.eps = param, lr, betas, eps
        self.m = torch.zeros_like(param)
        self.v = torch.zeros_like(param)
        self.steps = 0

    @torch.no_grad()
    def step(self):
        b1, b2 = self.betas
        self.steps += 1
        g = self.param.grad
        self.m.lerp_(g, 1 - b1)
        self.v.mul_(b2).addcmul_(g, g, value=1 - b2)
        bc1, bc2 = 1 - b1 ** self.steps, 1 - b2 ** self.steps
        denom = (self.v.sqrt() / math.sqrt(bc2)).add_(self.eps)
        self.param.addcdiv_(self.m, denom, value=-self.lr / bc1)

    def select(self, param: torch.Tensor, idx) -> FlatAdam:
        """The optimiser state of copies ``idx``, attached to ``param``."""
        new = FlatAdam(param, self.lr, self.betas, self.eps)
        idx = torch.as_tensor(idx)
        new.m, new.v, new.steps = self.m[idx].clone(), self.v[idx].clone(), self.steps
        return new


LOSS_LIMIT = 1e4   # a copy whose loss (normalised units) exceeds this has exploded: guards reset it


@torch.no_grad()
def guarded_step(opt: FlatAdam, loss: torch.Tensor, clip: float, bad: torch.Tensor) -> None:
    """:meth:`FlatAdam.step` with the guards of the native kernels, per copy.

    Each copy's gradient is scaled to norm <= ``clip``; a copy whose loss or gradient
    is not finite is flagged in ``bad`` (E,) bool and keeps its weights and Adam state
    (the caller resets it). Matches ``rlstm_train(..., clip, bad)`` in ``_kernels.c``.
    """
    g = opt.param.grad
    ss = (g * g).sum(1)
    bad |= ~torch.isfinite(loss) | ~torch.isfinite(ss)
    g.mul_(torch.where(ss > clip * clip, clip / ss.clamp_min(1e-30).sqrt(), torch.ones_like(ss))[:, None])
    g[bad] = 0.0
    keep = [t[bad].clone() for t in (opt.param.data, opt.m, opt.v)]
    opt.step()
    for t, saved in zip((opt.param.data, opt.m, opt.v), keep):
        t[bad] = saved


@torch.no_grad()
def reset_copies(param: torch.Tensor, opt: FlatAdam, init: torch.Tensor, which) -> None:
    """Copies ``which`` back to their weights ``init`` (same rows), with fresh Adam state."""
    idx = torch.as_tensor(which)
    param[idx] = init[idx]
    opt.m[idx] = 0.0
    opt.v[idx] = 0.0
