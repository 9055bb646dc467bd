"""Guards (clip > 0): gradient clipping and reset of a diverged copy, the same in both backends."""
import numpy as np
import pytest
import torch

from rlstm_utils.core.config import OnlineConfig, TrainConfig
from rlstm_utils.learning import fast, models, native, online, training

BACKENDS = ["torch"] + (["native"] if native.available() else [])


def _turns(n=40, k=3, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None]
    return [np.c_[np.sin(0.1 * t + j), np.cos(0.1 * t + j), 0.01 * t] + 0.01 * rng.standard_normal((n, 3))
            for j in range(k)]


def test_clipped_training_agrees_between_backends():
    if not native.available():
        pytest.skip("no C compiler")
    trajs = [t.astype(np.float32) for t in _turns()]
    cfg = TrainConfig(epochs=1, iters_per_traj=20, lr=0.05, clip=0.05)   # small: the clip bites
    a = models.build("lstm", 2, seeds=[0, 1])
    b = models.build("lstm", 2, seeds=[0, 1])
    training.pretrain(a, trajs, [0, 1], cfg, backend="native", progress=False)
    training.pretrain(b, trajs, [0, 1], cfg, backend="torch", progress=False)
    assert torch.allclose(a.flat, b.flat, atol=1e-4)           # the unguarded backends differ by ~3e-5 here too
    unclipped = models.build("lstm", 2, seeds=[0, 1])
    training.pretrain(unclipped, trajs, [0, 1], TrainConfig(epochs=1, iters_per_traj=20, lr=0.05),
                      backend="native", progress=False)
    assert not torch.allclose(a.flat, unclipped.flat, atol=1e-3)          # clipping changed the steps


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_nan_window_resets_only_that_copy_online(backend):
    trajs = _turns(k=2)
    trajs[1][1] = np.nan                         # one poisoned report early in trajectory 1
    pre = models.build("lstm", 1, seeds=[0])
    cfg = OnlineConfig(iters=20, clip=1.0)
    res = online.run(pre, trajs, [0], cfg, progress=False, backend=backend)
    assert res.resets[res.copies.index((0, 1))] > 0 and res.resets[res.copies.index((0, 0))] == 0
    for p in res.predictions.values():
        assert np.isfinite(p).all()               # the reset copy predicts from its pretrained weights
    plain = online.run(pre, trajs, [0], OnlineConfig(iters=20), progress=False, backend=backend)
    assert not np.isfinite(plain.predictions[(0, 1)]).all()                  # unguarded: NaN spreads


@pytest.mark.parametrize("backend", BACKENDS)
def test_an_exploding_loss_is_reset(backend):
    trajs = _turns(k=1)
    trajs[0][20:23] *= 1e4                        # a burst of absurd targets: huge but finite losses
    pre = models.build("lstm", 1, seeds=[0])
    res = online.run(pre, trajs, [0], OnlineConfig(iters=20, clip=1.0), progress=False, backend=backend)
    assert res.resets.sum() > 0


def test_reset_copies_restores_weights_and_adam_state():
    m = models.build("rnn", 3, seeds=[0, 1, 2])
    init = m.flat.detach().clone()
    opt = fast.FlatAdam(m.flat, 0.01)
    with torch.no_grad():
        m.flat += 1.0
    opt.m += 1.0
    fast.reset_copies(m.flat.data, opt, init, [1])
    assert torch.equal(m.flat[1], init[1]) and not torch.equal(m.flat[0], init[0])
    assert opt.m[1].abs().sum() == 0 and opt.m[0].abs().sum() > 0
