"""The look-ahead network's own spread: quantile regression that conditions, padding, shipping, the service using it."""
import numpy as np
import pytest

from rlstm_utils.encounters import generator
from rlstm_utils.encounters import lookahead_spread as ls
from rlstm_utils.predictors import lookahead as la
from rlstm_utils.predictors.imm import IMM
from rlstm_utils.surveillance import calibration
from rlstm_utils.surveillance.conflicts import calibrate_radius
from rlstm_utils.surveillance.setup import build_service, follow_config
from rlstm_utils.surveillance.uncertainty import FLOOR_H_M, scale_of


def test_the_quantile_fit_covers_each_group_where_one_factor_cannot():
    """Two kinds of window, one ten times as uncertain as the other, told apart by one input: the fitted quantile
    with one conformal factor covers 90 % in each group; a single radius covers 100 % of one and far below of the
    other (the per-pattern failure of a scale that does not see the pattern)."""
    rng = np.random.default_rng(3)
    n = 20_000
    kind = rng.integers(0, 2, 2 * n)
    x = np.stack([kind * 10.0, rng.normal(0, 5, 2 * n)], 1)
    sigma = np.where(kind == 1, 100.0, 10.0)
    e = np.abs(rng.normal(0, 1, (2 * n, 2))) * sigma[:, None]
    e[rng.random(e.shape) < 0.05] = np.nan                              # unscored cells are skipped
    q = ls.fit_quantile(x[:n], e[:n], ls.SpreadFit(hidden=(16,), epochs=15, batch=256))
    factor = calibrate_radius(e[n:n + n // 2] / q(x[n:n + n // 2]), 0.9)
    check = slice(n + n // 2, 2 * n)
    inside = e[check] <= factor * q(x[check])
    one = calibrate_radius(e[n:n + n // 2], 0.9)
    alone = e[check] <= one
    for k in (0, 1):
        rows = kind[check] == k
        ok = np.isfinite(e[check][rows])
        assert abs(inside[rows][ok].mean() - 0.9) < 0.025
        assert abs(alone[rows][ok].mean() - 0.9) > 0.08


@pytest.fixture(scope="module")
def shipped():
    return ls.load_default()


def test_the_shipped_spread_is_made_for_the_shipped_network_by_this_code(shipped):
    q = ls.QuantileNet.load(ls.SHIPPED)
    assert q.info.get("key") == ls.key_for(shipped, ls.SpreadFit()), (
        "the look-ahead network, its spread's code or its settings changed: refit the shipped spread with "
        "`python -m rlstm_utils.encounters.lookahead_spread` (about 4 minutes on 2 cores)")
    assert isinstance(shipped, ls.LookAheadWithSpread)
    f = np.asarray(shipped.spread.horizontal + shipped.spread.vertical)
    assert np.isfinite(f).all() and (0.7 < f).all() and (f < 1.5).all()        # a quantile fit, not a guess
    assert calibration.spread_for(shipped) is shipped.spread                           # follow takes it as it is


def test_a_padded_window_has_the_scale_of_the_unpadded_one_and_it_grows_from_the_noise(shipped):
    df, _ = generator.draw(2, seed=21)
    g = df[df.traj_id == df.traj_id.iloc[0]].sort_values("t")
    X, T = g[["lat", "lon", "alt"]].to_numpy(float)[:25], g.t.to_numpy(float)[:25]
    Xp, Tp = np.concatenate([np.repeat(X[:1], 40, 0), X]), np.concatenate([np.repeat(T[:1], 40), T])
    tau = np.array([[0.0, 5.0, 10.0, 45.0, 120.0, 300.0]])
    a, av = shipped.scale(X[None], T[None], tau)
    b, bv = shipped.scale(Xp[None], Tp[None], tau)
    assert np.allclose(a, b, rtol=0, atol=1e-9) and np.allclose(av, bv, rtol=0, atol=1e-9)
    assert a[0, 0] == FLOOR_H_M and a[0, -1] == a[0, -2]                       # the noise at 0 s; held beyond 120 s
    assert a[0, 1] == pytest.approx((a[0, 0] + a[0, 2]) / 2)
    assert scale_of(shipped) == shipped.scale and scale_of(IMM()).__name__ == "<lambda>"


def test_the_scales_kept_from_a_prediction_are_those_of_its_windows_only(shipped):
    """The service asks for positions, then scales of the same windows: the second comes from the first pass, and
    equals a fresh computation; other windows are computed afresh, not given the kept ones."""
    df, _ = generator.draw(2, seed=22)
    g = df[df.traj_id == df.traj_id.iloc[0]].sort_values("t")
    X, T = g[["lat", "lon", "alt"]].to_numpy(float), g.t.to_numpy(float)
    A, TA, B, TB = X[None, :40], T[None, :40], X[None, 10:60], T[None, 10:60]
    tau = np.array([[3.0, 10.0, 30.0, 75.0]])
    fresh = ls.LookAheadWithSpread(shipped.net, IMM(), shipped.quantile, shipped.spread)
    want_a, want_b = fresh.scale(A, TA, tau), fresh.scale(B, TB, tau)
    shipped.predict_at(A, TA, tau)
    for got, want in ((shipped.scale(A, TA, tau), want_a), (shipped.scale(B, TB, tau), want_b)):
        assert np.allclose(got[0], want[0], rtol=0, atol=1e-9) and np.allclose(got[1], want[1], rtol=0, atol=1e-9)
    assert not np.allclose(want_a[0], want_b[0])


def test_the_service_gives_network_tracks_the_networks_scale(shipped, tmp_path):
    from rlstm_utils.cli import follow as follow_cli
    from rlstm_utils.feeds import feed, sbs

    df, _ = generator.draw(2, seed=12)
    path = tmp_path / "feed.sbs"
    sbs.write_sbs(df, path)
    service = build_service(follow_config(status_every_s=0), None, follow_cli.learned_predictor("lookahead"))
    service.run(feed.replay(path, None, service.skipped))
    assert service.spread["lookahead"] is service.learned.spread
    n = service._size
    tr = service.tracks
    slots = np.flatnonzero(service.pred_ok[:n] & (service.pred_version[:n] == tr.version[:n]) & (tr.count[:n] > 0))
    by_net = [s for s in slots if service.names[service.pred_name[s]] == "lookahead"]
    assert by_net, "no track was old enough for the network"
    s = np.array(by_net)
    X, T = service.tracks.windows(s, la.WINDOW, pad=True)
    sh, sv = service.learned.scale(X, T, service.pred_tau[s])
    assert np.allclose(service.pred_sh[s], sh) and np.allclose(service.pred_sv[s], sv)
