import numpy as np
import pytest
import torch

from rlstm_utils.learning import models, native, training


def sine_trajs(n=4, length=40):
    t = np.linspace(0, 4 * np.pi, length)
    return [np.stack([np.sin(t + k), np.cos(t + k), 0.1 * t], 1).astype(np.float32) for k in range(n)]


def test_schedule_follows_the_protocol():
    cfg = training.TrainConfig(epochs=2, iters_per_traj=300)
    n_windows = [14, 1, 34]                               # trajectories of 30, 17 and 50 points
    s = training.schedule(n_windows, seed=0, cfg=cfg)
    assert len(s) == 2 * 3 * 300
    offsets = np.array([0, 14, 15])
    seen = []
    for block in s.reshape(6, 300):                      # each block: one trajectory, 300 iterations
        j = np.searchsorted(offsets, block[0], side="right") - 1
        assert ((block - offsets[j]) < n_windows[j]).all() and (block >= offsets[j]).all()
        seen.append(j)
    assert sorted(seen[:3]) == sorted(seen[3:]) == [0, 1, 2]   # every trajectory once per epoch
    assert np.array_equal(s, training.schedule(n_windows, seed=0, cfg=cfg))
    assert not np.array_equal(s, training.schedule(n_windows, seed=1, cfg=cfg))


def test_schedule_rejects_short_trajectories():
    with pytest.raises(ValueError, match="17"):
        training.schedule([0], 0, training.TrainConfig())


def test_pretraining_lowers_the_loss_and_is_reproducible():
    trajs = sine_trajs()
    cfg = training.TrainConfig(epochs=2, iters_per_traj=100)
    m1 = models.build("lstm", 2, seeds=[0, 1])
    l1, _ = training.pretrain(m1, trajs, [0, 1], cfg, progress=False)
    assert l1[-100:].mean() < 0.3 * l1[:100].mean()
    m2 = models.build("lstm", 2, seeds=[0, 1])
    l2, _ = training.pretrain(m2, trajs, [0, 1], cfg, progress=False)
    assert np.array_equal(l1, l2) and torch.equal(m1.flat, m2.flat)


BACKENDS = ["autograd", "torch"] + (["native"] if native.available() else [])


@pytest.mark.parametrize("arch", models.ARCHS)
def test_backends_train_to_the_same_weights(arch):
    """The readable reference (autograd), the PyTorch fast path and the C kernels agree."""
    trajs = sine_trajs(2, 25)
    cfg = training.TrainConfig(epochs=1, iters_per_traj=20)
    out = {}
    for backend in BACKENDS:
        m = models.build(arch, 2, seeds=[3, 4])
        losses, _ = training.pretrain(m, trajs, [3, 4], cfg, backend=backend, progress=False)
        out[backend] = (losses, m.flat.detach().clone())
    ref_l, ref_w = out["autograd"]
    for backend, (l, w) in out.items():
        np.testing.assert_allclose(l, ref_l, rtol=1e-4, atol=2e-5, err_msg=backend)
        torch.testing.assert_close(w, ref_w, atol=1e-4, rtol=0, msg=backend)


def test_native_is_used_when_it_builds():
    assert training.resolve_backend("auto") == ("native" if native.available() else "torch")
    with pytest.raises(ValueError):
        training.resolve_backend("gpu")
