import numpy as np
import pytest

from rlstm_utils.data import normalise, simulate
from rlstm_utils.learning import models, online, training
from rlstm_utils.studies import metrics


@pytest.fixture(scope="module")
def setup():
    """A pretrained LSTM and a steady turn it has never seen."""
    df = simulate.simulate(10, seed=2)
    scaler = normalise.ZScore.fit(df)
    trajs = [scaler.transform(g[["lat", "lon", "alt"]].to_numpy()).astype(np.float32)
             for _, g in df.groupby("traj_id")]
    model = models.build("lstm", 2, seeds=[0, 1])
    training.pretrain(model, trajs, [0, 1], training.TrainConfig(epochs=1, iters_per_traj=30), progress=False)
    # a steady 200 m-radius turn at 8 m/s, 2.5 s between reports: 40 points
    t = np.arange(40) * 2.5
    ang = 8.0 * t / 200.0
    lat = 36.0 + 200 * np.sin(ang) / 111_000
    lon = 120.0 + 200 * (1 - np.cos(ang)) / 90_000
    turn = np.stack([lat, lon, np.full_like(lat, 80.0)], 1)
    return model, scaler, scaler.transform(turn).astype(np.float32), turn


def errors(pred_norm, scaler, truth, steps):
    target = np.stack([truth[steps], truth[steps + 1]], 1)
    return metrics.point_errors(scaler.inverse(pred_norm), target)["j3d_geodesic_m"].mean()


def test_online_retraining_lowers_the_error_on_a_turn(setup):
    model, scaler, turn_norm, turn = setup
    cfg = online.OnlineConfig(iters=40)
    res = online.run(model, [turn_norm], [0, 1], cfg, record_before=True, progress=False)
    steps = res.steps
    frozen = models.predict(model, np.stack([turn_norm[t - 15:t] for t in steps]))   # (E, N, 2, 3)
    for r in range(2):
        e_online = errors(res.predictions[(r, 0)], scaler, turn, steps)
        e_frozen = errors(frozen[r], scaler, turn, steps)
        assert e_online < 0.5 * e_frozen
    assert res.predictions[(0, 0)].shape == (len(steps), 2, 3)
    assert steps[0] == 17 and steps[-1] == 38


def test_online_is_reproducible_and_copies_are_independent(setup):
    model, scaler, turn_norm, _ = setup
    other = turn_norm[::-1].copy()[:30]
    cfg = online.OnlineConfig(iters=10)
    a = online.run(model, [turn_norm, other], [5, 6], cfg, progress=False)
    b = online.run(model, [turn_norm, other], [5, 6], cfg, progress=False)
    for key in a.predictions:
        assert np.array_equal(a.predictions[key], b.predictions[key])
    alone = online.run(model.select([1]), [other], [6], cfg, progress=False, traj_keys=[1])
    np.testing.assert_allclose(alone.predictions[(0, 0)], a.predictions[(1, 1)], atol=1e-6)
    assert a.active.tolist()[0] == 4 and a.active.tolist()[-1] == 2    # short trajectory left


def test_reset_ablation_and_final_models(setup):
    model, _, turn_norm, _ = setup
    res = online.run(model, [turn_norm], [0, 1], online.OnlineConfig(iters=5, carry=False),
                     keep_final=True, progress=False)
    assert res.final.n_copies == 2
    assert not np.array_equal(res.final.flat.detach().numpy(), model.flat.detach().numpy())


def test_online_backends_agree(setup):
    from rlstm_utils.learning import native

    model, _, turn_norm, _ = setup
    cfg = online.OnlineConfig(iters=5)
    ref = online.run(model, [turn_norm[:25]], [0, 1], cfg, backend="autograd", progress=False)
    for backend in ["torch"] + (["native"] if native.available() else []):
        res = online.run(model, [turn_norm[:25]], [0, 1], cfg, backend=backend, progress=False)
        for key in ref.predictions:
            np.testing.assert_allclose(res.predictions[key], ref.predictions[key], atol=1e-4)


def test_history_frame_end_to_end():
    """Pretrain, follow and score with per-trajectory (history) normalisation."""
    from rlstm_utils.studies import evaluate

    df = simulate.simulate(8, seed=5)
    frame = normalise.HistoryZScore()
    ids = list(dict.fromkeys(df.traj_id))
    wins = [frame.windows(df[df.traj_id == i][["lat", "lon", "alt"]].to_numpy()) for i in ids]
    model = models.build("lstm", 2, seeds=[0, 1])
    training.pretrain(model, wins[:6], [0, 1], training.TrainConfig(epochs=1, iters_per_traj=20), progress=False)
    res = online.run(model, wins[6:], [0, 1], online.OnlineConfig(iters=10), progress=False)
    test = df[df.traj_id.isin(ids[6:])]
    win = evaluate.make_windows(test, 15, 2, frame)
    preds = evaluate.online_predictions(res, ids[6:], win)
    frozen = evaluate.network_predictions(model, win)
    for r in (0, 1):
        assert np.isfinite(preds[r]).all()
        e_online = metrics.point_errors(preds[r], win.Y)["j3d_geodesic_m"].mean()
        e_frozen = metrics.point_errors(frozen[r], win.Y)["j3d_geodesic_m"].mean()
        assert e_online < e_frozen


def test_fewer_iterations_options(setup):
    """Early stopping and the warm-start skip (off by default) spend fewer iterations, copies stay
    independent (each keeps its own Adam step count), and the turn is still learned."""
    model, scaler, turn_norm, turn = setup
    plain = online.run(model, [turn_norm], [0, 1], online.OnlineConfig(iters=40), progress=False)
    assert (plain.iterations == 40 * len(plain.steps)).all()
    cfg = online.OnlineConfig(iters=40, stop_patience=10, stop_tol=0.05)
    res = online.run(model, [turn_norm, turn_norm[:30]], [0, 1], cfg, progress=False)
    assert (res.iterations[:2] < 40 * len(res.steps)).all() and (res.iterations > 0).all()
    alone = online.run(model.select([1]), [turn_norm[:30]], [1], cfg, progress=False, traj_keys=[1])
    np.testing.assert_allclose(alone.predictions[(0, 0)], res.predictions[(1, 1)], atol=1e-6)
    frozen = models.predict(model, np.stack([turn_norm[t - 15:t] for t in res.steps]))
    for r in range(2):
        assert errors(res.predictions[(r, 0)], scaler, turn, res.steps) < 0.5 * errors(frozen[r], scaler, turn,
                                                                                        res.steps)
    skip = online.run(model.select([0]), [turn_norm], [0], online.OnlineConfig(iters=40, skip_radius=1e9),
                      progress=False)
    assert skip.iterations.tolist() == [40]          # trains at the first point only: nothing to compare yet


def test_fewer_iterations_backends_agree(setup):
    from rlstm_utils.learning import native

    model, _, turn_norm, _ = setup
    cfg = online.OnlineConfig(iters=10, stop_patience=3, skip_radius=0.05, clip=1.0)
    ref = online.run(model, [turn_norm[:25]], [0, 1], cfg, backend="autograd", progress=False)
    for backend in ["torch"] + (["native"] if native.available() else []):
        res = online.run(model, [turn_norm[:25]], [0, 1], cfg, backend=backend, progress=False)
        assert np.array_equal(res.iterations, ref.iterations)
        for key in ref.predictions:
            np.testing.assert_allclose(res.predictions[key], ref.predictions[key], atol=1e-4)
