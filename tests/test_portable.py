"""The portable build (the default) reproduces stored losses bit for bit.

``tests/data/portable_losses.npy``: the float32 losses of 50 Adam steps of 3 copies, for each case of
CASES, computed by the portable build of ``_kernels.c``. Its arithmetic is IEEE in source order with exp
and tanh written in the kernel, so any x86-64 machine (any vector width, any thread count) gives the same
bits. The inputs are made from integers only (no libm, no random generator but torch's seeded one, which
draws the initial weights). Regenerate (``python tests/test_portable.py``) only when the kernel's arithmetic
changes on purpose, and say so in the commit.
"""
from pathlib import Path

import numpy as np
import pytest
import torch

from rlstm_utils.learning import fast, models, native

REFERENCE = Path(__file__).parent / "data" / "portable_losses.npy"
# (arch, n_features, horizon, clip)
CASES = [("lstm", 3, 2, 0.0), ("lstm", 3, 2, 0.05), ("lstm", 4, 3, 0.0), ("lstm", 7, 9, 0.0),
         ("rnn", 3, 2, 0.0), ("bilstm", 3, 2, 0.0), ("mlp", 3, 2, 0.0)]
E, STEPS, ROWS = 3, 50, 300


def _data(n_features):
    k = np.arange(ROWS * n_features, dtype=np.int64)
    return (((k * 2654435761) % 65521) / 32760.0 - 1.0).astype(np.float32).reshape(ROWS, n_features)


def _losses(arch, n_features, horizon, clip, threads=2):
    model = models.build(arch, E, seeds=[11, 12, 13], n_features=n_features, horizon=horizon)
    opt = fast.FlatAdam(model.flat, lr=0.01)
    n_starts = ROWS - model.window - horizon
    starts = (np.arange(STEPS * E, dtype=np.int64).reshape(STEPS, E) * 7919) % n_starts
    bad = np.zeros(E, np.int32)
    return native.train(model, opt, _data(n_features), starts, threads, clip, bad, build="portable")


needs_native = pytest.mark.skipif(not native.available(), reason="no C compiler (or RLSTM_NATIVE=0)")


@needs_native
def test_portable_build_reproduces_the_stored_losses():
    ref = np.load(REFERENCE)
    for case, expected in zip(CASES, ref):
        got = _losses(*case)
        assert got.dtype == np.float32 and np.isfinite(got).all()
        assert np.array_equal(got, expected), f"{case}: max diff {np.abs(got - expected).max():.3e}"


@needs_native
def test_portable_results_do_not_depend_on_the_thread_count():
    assert np.array_equal(_losses("lstm", 3, 2, 0.0, threads=1), _losses("lstm", 3, 2, 0.0, threads=2))


@needs_native
@pytest.mark.parametrize("arch, n_features, horizon, clip, hidden, E",
                         [("lstm", 3, 2, 0.0, 16, 19), ("lstm", 4, 2, 0.05, 16, 19), ("lstm", 7, 9, 0.0, 16, 19),
                          ("lstm", 3, 2, 0.0, 9, 19), ("lstm", 4, 3, 0.05, 5, 19), ("lstm", 4, 2, 0.05, 16, 5),
                          ("lstm", 3, 2, 0.0, 16, 7), ("bilstm", 3, 2, 0.0, 16, 19), ("bilstm", 4, 3, 0.05, 5, 19),
                          ("bilstm", 3, 2, 0.0, 16, 7), ("lstm", 7, 2, 0.0, 16, 19), ("bilstm", 7, 2, 0.05, 16, 19),
                          ("bilstm", 4, 2, 0.0, 16, 19)])
def test_lstm_copies_across_simd_lanes_equal_copies_alone(arch, n_features, horizon, clip, hidden, E):
    """LSTM and BiLSTM blocks of LANES copies (4, 8 or 16 by vector width) run across SIMD lanes (_kernels.c,
    lanes_*; a BiLSTM is a forward and a reverse core and one head);
    a last block of fewer copies fills its spare lanes, or (fewer than LANES_MIN) they run copy by copy.
    Portable: a copy in a block gives the bits of the same copy trained alone, guards included (copy 3 sees
    a NaN window: flagged, frozen; the others unaffected). Odd hidden sizes take the kernel's remainder
    loops; E = 19, 7 and 5 take every kind of last block on 4, 8 and 16 lanes. Hidden 16 with horizon 2 and 3,
    4 or 7 inputs are the shapes lanes_step compiles with constant sizes; the others take its general code."""
    n = 30
    data = _data(n_features)
    data = np.concatenate([data, data[:30]])
    data[ROWS + 5] = np.nan                    # rows past ROWS: only copy 3's windows
    starts = (np.arange(n * E, dtype=np.int64).reshape(n, E) * 7919) % (ROWS - 15 - horizon)
    starts[:, 3] = ROWS
    group = models.build(arch, E, seeds=range(E), n_features=n_features, horizon=horizon, hidden=hidden)
    opt = fast.FlatAdam(group.flat)
    bad = np.zeros(E, np.int32)
    losses = native.train(group, opt, data, starts, 2, clip, bad, build="portable")
    for e in sorted({0, 3, min(15, E - 1), min(16, E - 1), E - 1}):
        alone = models.build(arch, 1, seeds=[e], n_features=n_features, horizon=horizon, hidden=hidden)
        o1, b1 = fast.FlatAdam(alone.flat), np.zeros(1, np.int32)
        la = native.train(alone, o1, data, starts[:, [e]].copy(), 2, clip, b1, build="portable")
        assert np.array_equal(la[:, 0], losses[:, e], equal_nan=True)
        assert np.array_equal(alone.flat.detach().numpy()[0], group.flat.detach().numpy()[e], equal_nan=True)
        assert np.array_equal(o1.v.numpy()[0], opt.v.numpy()[e], equal_nan=True) and b1[0] == bad[e]
    assert np.isnan(losses[:, 3]).all() and np.isfinite(losses[:, np.arange(E) != 3]).all()
    assert bad[3] == (clip > 0) and bad.sum() == bad[3]
    if clip > 0:                                 # guarded: copy 3 kept its initial weights
        init = models.build(arch, 1, seeds=[3], n_features=n_features, horizon=horizon, hidden=hidden)
        assert np.array_equal(group.flat.detach().numpy()[3], init.flat.detach().numpy()[0])


@needs_native
@pytest.mark.parametrize("arch, clip", [("lstm", 0.0), ("lstm", 0.05), ("bilstm", 0.0)])
def test_copies_with_non_finite_recurrent_weights_equal_copies_alone(arch, clip):
    """Step 0 has no recurrent products (h_{-1} = 0), in the lanes and in the copy-by-copy path alike, so a
    copy whose recurrent weights hold an infinity or a NaN (a user's model, say) gives the same losses and
    weights in a block as alone, NaN for NaN (a NaN's sign bit may differ). This guards the two paths
    skipping the same products: it fails if only the lanes skip them."""
    E, n, H, I = 19, 20, 16, 3
    data = _data(I)
    starts = (np.arange(n * E, dtype=np.int64).reshape(n, E) * 7919) % (ROWS - 17)
    group = models.build(arch, E, seeds=range(E))
    w_hh = 4 * H * I                              # first recurrent weight in a copy's parameter row
    with torch.no_grad():
        group.flat[2, w_hh + 5] = float("inf")
        group.flat[4, w_hh + 37] = float("nan")
    start = group.flat.detach().clone()
    opt, bad = fast.FlatAdam(group.flat), np.zeros(E, np.int32)
    losses = native.train(group, opt, data, starts, 2, clip, bad, build="portable")
    for e in (2, 4, 5):
        alone = models.build(arch, 1, seeds=[e])
        with torch.no_grad():
            alone.flat.copy_(start[e:e + 1])
        o1, b1 = fast.FlatAdam(alone.flat), np.zeros(1, np.int32)
        la = native.train(alone, o1, data, starts[:, [e]].copy(), 2, clip, b1, build="portable")
        assert np.array_equal(la[:, 0], losses[:, e], equal_nan=True)
        assert np.array_equal(alone.flat.detach().numpy()[0], group.flat.detach().numpy()[e], equal_nan=True)
        assert b1[0] == bad[e]
    assert np.isfinite(losses[:, 5]).all()


if __name__ == "__main__":
    REFERENCE.parent.mkdir(exist_ok=True)
    np.save(REFERENCE, np.stack([_losses(*case) for case in CASES]))
    print(f"wrote {REFERENCE}")
