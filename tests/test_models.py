"""The written-out cells equal PyTorch's, and ensemble copies are independent."""
import numpy as np
import pytest
import torch

from rlstm_utils.learning import fast, models, training

torch.manual_seed(0)


def copy_from(model, k, prefix_map):
    with torch.no_grad():
        for ours, theirs in prefix_map.items():
            model.p(ours)[k].copy_(theirs)


def reference(arch, H=16):
    if arch == "rnn":
        return torch.nn.RNN(3, H, batch_first=True)
    return torch.nn.LSTM(3, H, batch_first=True, bidirectional=(arch == "bilstm"))


@pytest.mark.parametrize("arch", ["rnn", "lstm", "bilstm"])
def test_cells_match_torch_outputs_and_gradients(arch):
    E, B = 3, 5
    ours = models.build(arch, n_copies=E, seeds=range(E))
    refs = [reference(arch) for _ in range(E)]
    heads = [torch.nn.Linear(32 if arch == "bilstm" else 16, 6) for _ in range(E)]
    for k, (ref, head) in enumerate(zip(refs, heads)):
        names = {"w_ih": ref.weight_ih_l0, "w_hh": ref.weight_hh_l0, "b_ih": ref.bias_ih_l0,
                 "b_hh": ref.bias_hh_l0, "fc_w": head.weight, "fc_b": head.bias}
        if arch == "bilstm":
            names.update({"w_ih_rev": ref.weight_ih_l0_reverse, "w_hh_rev": ref.weight_hh_l0_reverse,
                          "b_ih_rev": ref.bias_ih_l0_reverse, "b_hh_rev": ref.bias_hh_l0_reverse})
        copy_from(ours, k, names)
    X = torch.randn(E, B, 15, 3)
    Y = torch.randn(E, B, 2, 3)
    y_ours = ours(X)
    models.alpha(y_ours, Y).sum().backward()
    for k, (ref, head) in enumerate(zip(refs, heads)):
        _, h_n = ref(X[k])
        h = h_n[0] if arch != "rnn" else h_n
        h = torch.cat([h[0], h[1]], -1) if arch == "bilstm" else h[0]
        y_ref = head(h).view(B, 2, 3)
        torch.testing.assert_close(y_ours[k], y_ref, atol=1e-5, rtol=0)
        ((y_ref - Y[k]) ** 2).mean().backward()
        g_ours = ours.flat.grad[k]
        start, shape = ours.offsets["w_hh"]
        torch.testing.assert_close(g_ours[start:start + 16 * shape[0]].view(shape), ref.weight_hh_l0.grad,
                                   atol=1e-5, rtol=0)
        start, shape = ours.offsets["fc_w"]
        torch.testing.assert_close(g_ours[start:start + int(np.prod(shape))].view(shape), head.weight.grad,
                                   atol=1e-5, rtol=0)


def test_mlp_shape_and_layers():
    m = models.build("mlp", 2)
    assert m(torch.randn(2, 4, 15, 3)).shape == (2, 4, 2, 3)
    assert [n for n, _, _ in m.spec] == ["l0_w", "l0_b", "l1_w", "l1_b", "l2_w", "l2_b", "fc_w", "fc_b"]
    assert m.p("l0_w").shape == (2, 100, 45)


def test_copies_are_seeded_independently():
    a = models.build("lstm", 3, seeds=[7, 8, 9])
    b = models.build("lstm", 1, seeds=[8])
    assert torch.equal(a.flat[1], b.flat[0])
    assert not torch.equal(a.flat[0], a.flat[1])


def test_flat_adam_matches_torch_adam():
    m1, m2 = models.build("lstm", 2, seeds=[1, 2]), models.build("lstm", 2, seeds=[1, 2])
    ours, ref = fast.FlatAdam(m1.flat, lr=0.01), torch.optim.Adam([m2.flat], lr=0.01)
    for _ in range(5):
        X, Y = torch.randn(2, 1, 15, 3), torch.randn(2, 1, 2, 3)
        fast.autograd_loss_and_grad(m1, X, Y)
        ours.step()
        ref.zero_grad()
        models.alpha(m2(X), Y).sum().backward()
        ref.step()
    torch.testing.assert_close(m1.flat, m2.flat, atol=1e-6, rtol=0)


@pytest.mark.parametrize("arch", models.ARCHS)
def test_copy_trained_in_a_group_equals_copy_trained_alone(arch):
    rng = np.random.default_rng(0)
    trajs = [rng.standard_normal((25, 3)).astype(np.float32) for _ in range(3)]
    cfg = training.TrainConfig(epochs=1, iters_per_traj=5)
    group = models.build(arch, 3, seeds=[10, 11, 12])
    alone = models.build(arch, 1, seeds=[11])
    lg, _ = training.pretrain(group, trajs, [10, 11, 12], cfg, progress=False)
    la, _ = training.pretrain(alone, trajs, [11], cfg, progress=False)
    torch.testing.assert_close(group.flat[1], alone.flat[0], atol=1e-6, rtol=0)
    np.testing.assert_allclose(lg[:, 1], la[:, 0], atol=1e-6)


def test_select_copies_weights():
    m = models.build("rnn", 4, seeds=range(4))
    s = m.select([3, 1])
    assert torch.equal(s.flat[0], m.flat[3]) and s.n_copies == 2
    with torch.no_grad():
        s.flat += 1
    assert not torch.equal(s.flat[1], m.flat[1])


@pytest.mark.parametrize("arch", ["lstm", "rnn", "bilstm"])
@pytest.mark.parametrize("n_windows", [1, 3])
def test_a_copys_prediction_does_not_depend_on_the_other_copies(arch, n_windows):
    """The same bits for a copy predicted alone, in an ensemble, or at another position in it
    (RLSTM predicts one window per copy; the ensemble shrinks as trajectories end). Not the MLP:
    its 100-wide products round by batch position in torch's AVX2 kernels even with several rows
    (a known limit; no online predictor uses it)."""
    E = 9
    m = models.build(arch, E, seeds=range(E))
    X = np.random.default_rng(0).normal(size=(E, n_windows, 15, 3)).astype(np.float32)
    together = models.predict(m, X)
    perm = np.random.default_rng(1).permutation(E)
    assert np.array_equal(models.predict(m.select(list(perm)), X[perm]), together[perm])
    for e in range(E):
        assert np.array_equal(models.predict(m.select([e]), X[e:e + 1])[0], together[e])
