"""The hindcast gate: a learned predictor is used on a track only where its own recent prediction was no worse
than the filter's; elsewhere the track is the filter's, exactly."""
import numpy as np
import pytest

from rlstm_utils.encounters import generator, lookahead_spread
from rlstm_utils.feeds import feed, sbs
from rlstm_utils.predictors.hindcast import Hindcast
from rlstm_utils.surveillance import predict
from rlstm_utils.surveillance.setup import build_service, follow_config


class Offset:
    """``inner`` with every prediction moved ``metres`` north: a network wrong in a way no filter is."""

    def __init__(self, inner, metres: float):
        self.inner, self.metres = inner, metres
        self.name, self.window, self.min_points, self.pads = "offset", inner.window, inner.min_points, True
        self.spread, self.fallback = inner.spread, inner.fallback

    def predict_at(self, X, T, tau_f):
        out = self.inner.predict_at(X, T, tau_f).copy()
        out[..., 0] += self.metres / 111_320.0
        return out

    def scale(self, X, T, tau_f):
        return self.inner.scale(X, T, tau_f)


@pytest.fixture(scope="module")
def encounters(tmp_path_factory):
    df, truth = generator.draw(6, 11)
    path = tmp_path_factory.mktemp("hindcast") / "six.sbs"
    sbs.write_sbs(df, path)
    return path, df


def _served(path, learned):
    service = build_service(follow_config(predictor="imm", status_every_s=0), None, learned)
    summary = service.run(feed.replay(path, None, service.skipped))
    return service, summary


def _windows(df, gate, n=40):
    """Windows the gate would see: each flight's reports up to a few points in its life, padded as the service pads."""
    X, T = [], []
    for _, g in df.sort_values("t").groupby("traj_id"):
        pts = g[["lat", "lon", "alt"]].to_numpy()
        t = g.t.to_numpy()
        for end in np.linspace(5, len(g), 4).astype(int):
            back = np.minimum(gate.window - np.arange(gate.window), end)
            idx = end - back
            X.append(pts[idx])
            T.append(t[idx])
    return np.array(X)[:n * 4], np.array(T)[:n * 4]


def test_a_network_wrong_by_500_m_is_refused_where_the_filter_did_better_and_a_good_one_mostly_kept(encounters):
    _, df = encounters
    net = lookahead_spread.load_default()
    imm = predict.motion("imm")
    good, bad = Hindcast(net), Hindcast(Offset(net, 500.0))
    X, T = _windows(df, good)
    ok, e_net, e_imm = good.hindcast(X, T, imm)
    assert ok.any() and not ok.all()                              # young windows have none
    assert np.isnan(e_net[~ok]).all() and np.isfinite(e_net[ok]).all()
    ok_bad, e_bad, e_imm_bad = bad.hindcast(X, T, imm)
    kept = bad.accepts(X, T, imm)
    assert kept[~ok].all()                                        # no evidence yet: the network, as ungated
    assert (kept[ok] == (e_bad[ok] <= e_imm_bad[ok] + 5.0)).all() and e_bad[ok].min() > 400
    assert kept[ok].mean() < 0.1                                  # refused wherever the filter came closer
    assert good.accepts(X, T, imm)[ok].mean() > 0.5               # in its own distribution it has earned it


def test_the_hindcast_is_causal_a_later_report_changes_nothing_before_it(encounters):
    _, df = encounters
    gate = Hindcast(lookahead_spread.load_default())
    X, T = _windows(df, gate)
    ok, e_net, e_imm = gate.hindcast(X, T, predict.motion("imm"))
    X2, T2 = X.copy(), T.copy()
    X2[:, -1, 0] += 0.001                                         # the latest report moved 111 m
    ok2, e_net2, e_imm2 = gate.hindcast(X2, T2, predict.motion("imm"))
    assert (ok == ok2).all()
    # the predictions come from reports before the latest, so only the errors measured against it change
    assert not np.allclose(e_net[ok], e_net2[ok])


def test_where_the_gate_refuses_the_network_the_service_predicts_exactly_as_the_filter(encounters):
    path, _ = encounters
    gated, summary = _served(path, Hindcast(Offset(lookahead_spread.load_default(), 500.0)))
    plain, _ = _served(path, None)
    used = gated.pred_ok & plain.pred_ok & (np.asarray(gated.names)[gated.pred_name] == "imm")
    assert used.any()
    np.testing.assert_allclose(gated.pred_xyz[used], plain.pred_xyz[used])
    assert gated.stats["predicted_by_imm"] > gated.stats["predicted_by_offset-hindcast"] > 0


def test_follow_and_nodes_offer_the_gated_network_and_the_halo_covers_its_longer_window():
    from types import SimpleNamespace

    from rlstm_utils.cli import follow, nodes
    from rlstm_utils.predictors.hindcast import EXTRA
    from rlstm_utils.predictors.lookahead import WINDOW

    gated = follow.learned_predictor("lookahead-hindcast")
    assert isinstance(gated, Hindcast) and gated.window == WINDOW + EXTRA and gated.name == "lookahead-hindcast"
    assert nodes._learned_window(SimpleNamespace(learned="lookahead-hindcast")) == WINDOW + EXTRA
    assert nodes._learned_window(SimpleNamespace(learned="lookahead")) == WINDOW
