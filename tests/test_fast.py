"""The hand-written backward passes agree with autograd on the reference cells."""
import numpy as np
import pytest
import torch

from rlstm_utils.learning import fast, models, native


@pytest.mark.parametrize("arch", models.ARCHS)
@pytest.mark.parametrize("E, B", [(1, 1), (4, 3)])
def test_fast_gradients_equal_autograd(arch, E, B):
    torch.manual_seed(E * 10 + B)
    m = models.build(arch, E, seeds=range(E))
    X, Y = torch.randn(E, B, 15, 3), torch.randn(E, B, 2, 3)
    loss_ref = fast.autograd_loss_and_grad(m, X, Y)
    g_ref = m.flat.grad.clone()
    m.flat.grad = None
    loss = fast.loss_and_grad(m, X, Y)
    torch.testing.assert_close(loss, loss_ref, atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(m.flat.grad, g_ref, atol=1e-6, rtol=1e-4)


def test_fast_training_follows_the_reference_path():
    """Ten Adam steps: the fast path and autograd land on the same weights."""
    a, b = models.build("lstm", 2, seeds=[0, 1]), models.build("lstm", 2, seeds=[0, 1])
    oa, ob = fast.FlatAdam(a.flat), fast.FlatAdam(b.flat)
    g = torch.Generator().manual_seed(0)
    for _ in range(10):
        X, Y = torch.randn(2, 1, 15, 3, generator=g), torch.randn(2, 1, 2, 3, generator=g)
        fast.loss_and_grad(a, X, Y)
        oa.step()
        fast.autograd_loss_and_grad(b, X, Y)
        ob.step()
    torch.testing.assert_close(a.flat, b.flat, atol=1e-5, rtol=0)


@pytest.mark.skipif(not native.available(), reason="no C compiler")
@pytest.mark.parametrize("arch", models.ARCHS)
def test_native_gradients_equal_autograd(arch):
    rng = np.random.default_rng(1)
    data = rng.standard_normal((100, 3)).astype(np.float32)
    starts = np.array([0, 40, 83])
    m = models.build(arch, 3, seeds=[5, 6, 7])
    win = torch.as_tensor(data[starts[:, None] + np.arange(17)]).unsqueeze(1)
    loss_ref = fast.autograd_loss_and_grad(m, win[:, :, :15], win[:, :, 15:])
    loss, grads = native.grad(m, data, starts)
    np.testing.assert_allclose(loss, loss_ref.numpy(), atol=1e-6, rtol=1e-5)
    np.testing.assert_allclose(grads, m.flat.grad.numpy(), atol=1e-6, rtol=1e-4)


@pytest.mark.skipif(not native.available(), reason="no C compiler")
def test_native_rejects_windows_past_the_data():
    m = models.build("lstm", 1)
    with pytest.raises(IndexError):
        native.train(m, fast.FlatAdam(m.flat), np.zeros((20, 3), np.float32), np.array([[5]]))


@pytest.mark.skipif(not native.available(), reason="no C compiler")
@pytest.mark.parametrize("n_features, horizon", [(3, 2), (4, 2), (7, 9)])
def test_native_lstm_lanes_train_like_autograd(n_features, horizon):
    """E = 17: sixteen LSTM copies across SIMD lanes plus one alone; 20 Adam steps follow autograd."""
    E, n = 17, 20
    rng = np.random.default_rng(2)
    data = rng.standard_normal((200, n_features)).astype(np.float32)
    starts = rng.integers(0, 200 - 15 - horizon, (n, E))
    a = models.build("lstm", E, seeds=range(E), n_features=n_features, horizon=horizon)
    b = models.build("lstm", E, seeds=range(E), n_features=n_features, horizon=horizon)
    oa, ob = fast.FlatAdam(a.flat), fast.FlatAdam(b.flat)
    la = native.train(a, oa, data, starts)
    X, span = torch.as_tensor(data), torch.arange(15 + horizon)
    for i in range(n):
        win = X[torch.as_tensor(starts[i])[:, None] + span].unsqueeze(1)
        lb = fast.autograd_loss_and_grad(b, win[:, :, :15], win[:, :, 15:])
        np.testing.assert_allclose(la[i], lb.numpy(), atol=2e-6, rtol=1e-4)
        ob.step()
    torch.testing.assert_close(a.flat, b.flat, atol=1e-4, rtol=0)
