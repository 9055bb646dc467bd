"""The online mixture as a live predictor: per-track weights from the reports that arrive."""
import numpy as np

from rlstm_utils.data import geo, heldout
from rlstm_utils.predictors import MotionPredictor
from rlstm_utils.predictors.mixture import OnlineMixture
from rlstm_utils.predictors.residual import Hold
from rlstm_utils.surveillance.mixture_adapter import MixtureAdapter


def windows_along(case="straight_antimeridian", w=15):
    g = heldout.geometry_cases(seed=0, gnss_sigma_m=0.0, baro_sigma_m=0.0)
    g = g[g.traj_id == g[g.case == case].traj_id.iloc[0]]
    P, t = g[["lat", "lon", "alt"]].to_numpy(float), g.t.to_numpy(float)
    return [(P[i - w:i], t[i - w:i]) for i in range(w, len(P) + 1)]


def adapter():
    experts = [MotionPredictor.named("cv", m=2), MotionPredictor(Hold(horizon=2))]
    return MixtureAdapter(OnlineMixture("mix", experts, val_mse=[[100.0, 400.0], [100.0, 400.0]], pseudo=2.0,
                                        power=2.0))


def test_without_updates_it_is_the_validation_combination():
    a = adapter()
    X, T = windows_along()[0]
    assert np.allclose(a.weights([None]), 0.5)                       # equal validation errors: equal weights
    pred = a.predict_at(X[None], T[None], np.array([[2.0, 4.0]]))
    assert np.isfinite(pred).all() and pred.shape == (1, 2, 3)


def test_the_weights_follow_the_expert_that_predicts_this_track():
    a = adapter()
    for X, T in windows_along()[:30]:                                  # a straight line: cv is exact, hold is not
        a.update(["abc123"], X[None], T[None])
        a.predict_at(X[None], T[None], np.array([[2.0, 4.0]]))
    w = a.weights(["abc123"])[:, 0]
    assert w[0] > 0.99
    (X, T), (Xn, Tn) = windows_along()[31:33]
    a.update(["abc123"], X[None], T[None])                            # the service calls update, then predict_at
    pred = a.predict_at(X[None], T[None], np.array([[Tn[-1] - T[-1], 10.0]]))[0]     # at the next report's time
    nxt = Xn[-1]
    e, n, u = geo.geodetic_to_enu(pred[0, 0], pred[0, 1], pred[0, 2], nxt[0], nxt[1], nxt[2])
    assert np.hypot(e, n) < 1.0                             # exact, across the antimeridian: no 180-degree jump
    a.forget("abc123")
    assert "abc123" not in a.S and "abc123" not in a.last


def test_a_repeated_window_is_not_counted_twice():
    a = adapter()
    (X0, T0), (X1, T1) = windows_along()[:2]
    a.update(["t"], X0[None], T0[None])
    a.update(["t"], X1[None], T1[None])
    a.update(["t"], X1[None], T1[None])                                # no new report: nothing learnt
    assert a.D["t"] == 1.0


def test_a_new_service_starts_the_mixture_afresh():
    from rlstm_utils.surveillance.service import Service

    a = adapter()
    for X, T in windows_along()[:5]:
        a.update(["abc123"], X[None], T[None])
    assert a.S
    Service(learned=a)                                                 # another feed: other UAVs
    assert not a.S and not a.last
