"""The look-ahead network: causal samples, padding, symmetry, the shipped weights, and follow running it."""
import json

import numpy as np
import pytest

from rlstm_utils.core.errors import DataError
from rlstm_utils.data import geo, heldout
from rlstm_utils.encounters import generator
from rlstm_utils.encounters import lookahead_training as training
from rlstm_utils.feeds.sbs import Position
from rlstm_utils.predictors import lookahead as la
from rlstm_utils.predictors.imm import IMM
from rlstm_utils.surveillance.tracks import TrackConfig, Tracks


def random_net(seed=0, hidden=16):
    rng = np.random.default_rng(seed)
    sizes = (la.FEATURES, hidden, len(la.LEADS) * 3)
    weights = [(rng.normal(0, 0.3, (a, b)), rng.normal(0, 0.1, b)) for a, b in zip(sizes, sizes[1:])]
    return la.Net(weights, np.zeros(la.FEATURES), np.full(la.FEATURES, 50.0), np.full(sizes[-1], 20.0))


@pytest.fixture(scope="module")
def flights():
    df, _ = generator.draw(3, seed=11)
    return df.sort_values(["traj_id", "t"], kind="stable").reset_index(drop=True)


def test_samples_see_only_the_past_and_their_targets_are_the_truth_later(flights):
    X, T, Y = next(training.windows(flights))
    ids = flights.traj_id.to_numpy()
    anchors = np.flatnonzero(flights.groupby("traj_id").cumcount().to_numpy() >= la.PRIOR_POINTS - 1)
    for k in (0, 7, len(anchors) // 2, len(anchors) - 1):
        r = anchors[k]
        g = flights[ids == ids[r]]
        assert T[k, -1] == flights.t[r] and (T[k] <= flights.t[r]).all() and (np.diff(T[k]) >= 0).all()
        assert np.array_equal(X[k, -1], flights.loc[r, ["lat", "lon", "alt"]].to_numpy(float))
        assert set(T[k]) <= set(g.t)                                        # its own flight's reports only
        want = flights.t[r] + np.asarray(la.LEADS)
        inside = want <= g.t.iloc[-1]
        truth = np.interp(want, g.t, g.lat_true)
        assert np.allclose(Y[k, inside, 0], truth[inside], atol=1e-9) and np.isnan(Y[k, ~inside]).all()


def test_a_window_padded_with_its_first_report_predicts_as_the_unpadded_one(flights):
    model = la.LookAhead(random_net())
    g = flights[flights.traj_id == flights.traj_id.iloc[0]]
    X, T = g[["lat", "lon", "alt"]].to_numpy(float)[:20], g.t.to_numpy(float)[:20]
    Xp, Tp = np.concatenate([np.repeat(X[:1], 30, 0), X]), np.concatenate([np.repeat(T[:1], 30), T])
    tau = np.array([[2.0, 10.0, 25.0, 60.0, 150.0]])
    a = model.predict_at(X[None], T[None], tau)
    b = model.predict_at(Xp[None], Tp[None], tau)
    assert np.allclose(a, b, rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="at least 15"):
        model.predict_at(X[None, :10], T[None, :10], tau)


def test_a_time_predicts_the_same_whatever_else_is_asked(flights):
    """The IMM steps its modes once per column asked, so alone it moves a 30 s prediction when the next reports are
    asked first (as the service asks); the network's prior does not, and at the look-aheads it was trained on it is
    the prior of its features."""
    model = la.LookAhead(random_net())
    g = flights[flights.traj_id == flights.traj_id.iloc[1]]
    X, T = g[["lat", "lon", "alt"]].to_numpy(float)[None, 10:60], g.t.to_numpy(float)[None, 10:60]
    alone = model.predict_at(X, T, np.array([[30.0, 90.0]]))
    beside = model.predict_at(X, T, np.array([[2.0, 4.0, 10.0, 20.0, 30.0, 45.0, 60.0, 90.0]]))
    assert np.allclose(alone, beside[:, [4, 7]], rtol=0, atol=1e-9)
    P, tau, _ = la.kinematics.to_local(X, T)
    Pp, tp = P[:, -la.PRIOR_POINTS:], tau[:, -la.PRIOR_POINTS:]
    leads = np.asarray(la.LEADS)[None]
    assert np.allclose(la.prior_at(IMM(), Pp, tp, leads), IMM()._predict_local(Pp, tp, leads), rtol=0, atol=1e-9)
    imm = IMM()._predict_local(Pp, tp, np.array([[2.0, 4.0, 30.0]]))[:, 2]
    assert not np.allclose(imm, IMM()._predict_local(Pp, tp, np.array([[30.0]]))[:, 0], rtol=0, atol=1e-3)


def test_tracks_pad_the_windows_of_young_tracks_with_their_first_point():
    tr = Tracks(TrackConfig(capacity=8))
    for k in range(5):
        tr.add(Position("abc", 10.0 + 2 * k, 36.0 + 1e-4 * k, 120.0, 100.0))
    slot = tr.slot_of["abc"]
    X, T = tr.windows([slot], 8, pad=True)
    assert list(T[0]) == [10.0] * 4 + [12.0, 14.0, 16.0, 18.0]
    assert np.array_equal(X[0, :4], np.repeat(X[0, :1], 4, 0))
    assert np.array_equal(tr.windows([slot], 3)[1], T[:, -3:])
    from rlstm_utils.surveillance.predict import horizons

    assert np.array_equal(horizons(T, 2, (10.0,)), horizons(tr.windows([slot], 5)[1], 2, (10.0,)))   # 2 s, not 8/7


def test_the_mirrored_samples_are_the_features_of_the_mirrored_flight():
    t = np.arange(0.0, 90.0, 2.0)
    e, n = 12.0 * t, 40.0 * np.sin(t / 15.0)                     # heading east at the end? the frame handles it
    u = 50.0 + 0.2 * t
    lat0, lon0 = 47.0, 8.0

    def window(sign):
        lat, lon, alt = geo.enu_to_geodetic(e, sign * n, u, lat0, lon0, 0.0)
        return np.stack([lat, lon, alt], -1)[None], t[None]

    x, *_ = la.features(*window(1), IMM())
    xm, *_ = la.features(*window(-1), IMM())
    mirrored, _ = la._mirrored(x, np.zeros((1, len(la.LEADS), 3)))
    assert np.allclose(mirrored[1], xm[0], atol=1e-3)             # metres: equal up to the plane's curvature


def test_across_the_antimeridian_it_predicts_as_anywhere_else():
    g = heldout.geometry_cases(seed=0, gnss_sigma_m=0.0, baro_sigma_m=0.0)
    g = g[g.traj_id == g[g.case == "straight_antimeridian"].traj_id.iloc[0]]
    X, T = g[["lat", "lon", "alt"]].to_numpy(float)[None, :40], g.t.to_numpy(float)[None, :40]
    pred = la.LookAhead(random_net()).predict_at(X, T, np.array([[10.0, 30.0]]))
    e, n, _ = geo.geodetic_to_enu(pred[0, :, 0], pred[0, :, 1], pred[0, :, 2], X[0, -1, 0], X[0, -1, 1], X[0, -1, 2])
    assert np.isfinite(pred).all() and np.hypot(e, n).max() < 5_000    # no 360-degree jump


def test_weights_round_trip_and_a_damaged_file_is_refused(tmp_path):
    net = random_net()
    net.save(tmp_path / "w.npz")
    back = la.Net.load(tmp_path / "w.npz")
    assert back.digest() == net.digest()
    meta = json.loads((tmp_path / "w.json").read_text())
    (tmp_path / "w.json").write_text(json.dumps({**meta, "digest": "0" * 16}))
    with pytest.raises(DataError, match="damaged"):
        la.Net.load(tmp_path / "w.npz")


def test_the_quick_protocol_trains_a_network_that_keeps_its_prior_in_check():
    predictor, info = training.train(training.QUICK)
    net, prior = np.array(info["stop_error_m"]["net"]), np.array(info["stop_error_m"]["prior"])
    assert info["samples"] > 500 and np.isfinite(net).all()
    assert (net < 3 * prior).all()              # a few epochs on 8 encounters: no gain asked, no blow-up either


def test_the_shipped_weights_are_made_by_this_code():
    net = la.Net.load(training.SHIPPED)
    assert net.info.get("cache_key") == training.cache_key(training.Protocol()), (
        "the look-ahead network's code, its prior's or the encounter model's changed: retrain the shipped weights "
        "with `python -m rlstm_utils.encounters.lookahead_training` (about 15 minutes on 2 cores)")
    listed = {s["dataset"] for s in net.info["sources"]}
    assert listed == {"encounter-model", "adsb-real", "uav-sim"}


def test_the_shipped_network_beats_its_prior_on_flights_of_a_new_seed():
    df = training.encounter_flights([4242], per_seed=10)        # a seed in no set: neither trained nor chosen on
    x, y, e_prior = training.samples(df, IMM())
    net = la.Net.load(training.SHIPPED)
    e_net = np.linalg.norm(net(x).reshape(y.shape) - y, axis=-1)
    far = np.asarray(la.LEADS) >= 30
    ok = np.isfinite(e_prior)
    assert np.nanmean(np.where(ok, e_net, np.nan)[:, far]) < 0.8 * np.nanmean(e_prior[:, far])


def test_follow_runs_it_live(tmp_path):
    from rlstm_utils.cli import follow as follow_cli
    from rlstm_utils.feeds import feed, sbs
    from rlstm_utils.surveillance.setup import build_service, follow_config

    df, _ = generator.draw(2, seed=12)
    path = tmp_path / "feed.sbs"
    sbs.write_sbs(df, path)
    learned = follow_cli.learned_predictor("lookahead")
    service = build_service(follow_config(probe="radius", level=0.0, status_every_s=0), None, learned)
    assert service.tracks.config.capacity >= la.WINDOW
    summary = service.run(feed.replay(path, None, service.skipped))
    assert summary["reports"] > 0 and service.stats["predicted_by_lookahead"] > 0
    assert service.stats["predicted_by_kf"] > 0                        # young tracks: the motion model


def test_saved_spreads_know_the_networks_weights():
    from rlstm_utils.surveillance import predict

    a, b = la.LookAhead(random_net(0)), la.LookAhead(random_net(1))
    assert predict.describe(a) == predict.describe(la.LookAhead(random_net(0)))
    assert predict.describe(a)["weights"] != predict.describe(b)["weights"]        # a retrained network recalibrates
    assert predict.describe(a)["prior"]["params"] == IMM().params
