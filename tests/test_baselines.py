import numpy as np

from rlstm_utils.data import geo
from rlstm_utils.predictors import kinematics


def windows_from_enu(P, T, lat0=36.0, lon0=120.0):
    lat, lon, alt = geo.enu_to_geodetic(P[..., 0], P[..., 1], P[..., 2], lat0, lon0, 0.0)
    return np.stack([lat, lon, alt], -1), T


def test_constant_velocity_is_exact_on_straight_flight():
    T = np.tile(np.arange(15) * 2.0, (4, 1))
    v = np.array([[5.0, -3.0, 1.0]])
    P = T[..., None] * v[:, None]
    X, T = windows_from_enu(P, T)
    pred = kinematics.ConstantVelocity(m=6).predict(X, T)
    truth, _ = windows_from_enu((T[:, -1:, None] + np.array([2.0, 4.0])[None, :, None]) * v[:, None], T)
    e, n, u = geo.geodetic_to_enu(pred[..., 0], pred[..., 1], pred[..., 2],
                                  truth[..., 0], truth[..., 1], truth[..., 2])
    assert np.abs(np.stack([e, n, u])).max() < 0.05


def test_constant_acceleration_is_exact_on_a_parabola():
    T = np.tile(np.arange(15) * 2.5, (2, 1))
    P = np.stack([0.5 * 0.4 * T ** 2, 3 * T, np.zeros_like(T)], -1)
    X, T = windows_from_enu(P, T)
    pred = kinematics.ConstantAcceleration(m=8).predict(X, T)
    tf = T[:, -1:] + np.array([2.5, 5.0])
    truth, _ = windows_from_enu(np.stack([0.2 * tf ** 2, 3 * tf, np.zeros_like(tf)], -1), T)
    e, n, _ = geo.geodetic_to_enu(pred[..., 0], pred[..., 1], 0, truth[..., 0], truth[..., 1], 0)
    assert np.hypot(e, n).max() < 0.2


def test_kalman_matches_filterpy_step_by_step():
    from filterpy.kalman import KalmanFilter

    rng = np.random.default_rng(0)
    tau = np.cumsum(rng.uniform(2, 3, 15))
    tau -= tau[-1]
    z = 4.0 * tau + rng.normal(0, 3, 15)
    q, r, tf = 0.5, 3.0, np.array([2.5, 5.0])
    ours = kinematics.kalman_cv(z[None], tau[None], tf[None], np.array([q]), np.array([r]))[0]
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.x = np.array([[z[0]], [0.0]])
    kf.P = np.diag([r ** 2, 30.0 ** 2])
    kf.H = np.array([[1.0, 0.0]])
    kf.R = np.array([[r ** 2]])
    for k in range(1, 15):
        dt = tau[k] - tau[k - 1]
        kf.F = np.array([[1, dt], [0, 1]])
        kf.Q = q * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
        kf.predict()
        kf.update(np.array([[z[k]]]))
    ref = kf.x[0, 0] + kf.x[1, 0] * tf
    np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-9)


def test_kalman_rows_are_independent():
    """A batch of rows (each its own q, r, times) gives each row's result alone."""
    rng = np.random.default_rng(3)
    M = 6
    tau = np.cumsum(rng.uniform(0.5, 4.0, (M, 15)), 1)
    tau -= tau[:, -1:]
    z = rng.normal(0, 50, (M, 15)).cumsum(1)
    q, r = rng.choice([0.01, 0.5, 5.0], M), rng.choice([1.0, 3.0, 10.0], M)
    tf = rng.uniform(1, 6, (M, 2))
    batch = kinematics.kalman_cv(z, tau, tf, q, r)
    for m in range(M):
        alone = kinematics.kalman_cv(z[m:m + 1], tau[m:m + 1], tf[m:m + 1], q[m:m + 1], r[m:m + 1])
        np.testing.assert_array_equal(batch[m], alone[0])


def test_fit_chooses_on_training_windows():
    rng = np.random.default_rng(1)
    T = np.tile(np.arange(17) * 2.0, (50, 1))
    P = T[..., None] * np.array([8.0, 0, 0]) + rng.normal(0, 3, (50, 17, 3)) * [1, 1, 0.2]
    X, T = windows_from_enu(P, T)
    cv = kinematics.ConstantVelocity().fit(X[:, :15], T[:, :15], X[:, 15:])
    assert cv.params["m"] >= 6           # noisy straight flight: long fits win
    kf = kinematics.KalmanCV().fit(X[:, :15], T[:, :15], X[:, 15:])
    assert set(kf.params) == {"q_h", "r_h", "q_v", "r_v"} and kf.params["q_h"] <= 0.5


def test_a_repeated_fit_on_the_same_windows_reuses_the_search(monkeypatch):
    rng = np.random.default_rng(4)
    T = np.cumsum(rng.uniform(1.5, 2.5, (40, 15)), 1)
    X = np.stack([36 + 1e-4 * T, 120 + 1e-4 * T + rng.normal(0, 1e-5, T.shape), 100 + 0 * T], -1)
    Y = X[:, -2:] + 2e-4
    first = kinematics.KalmanCV().fit(X, T, Y)
    searches = []
    def search(self, *windows):
        searches.append(windows)
        self.scores = {}

    monkeypatch.setattr(kinematics.MotionModel, "_search", search)
    again = kinematics.KalmanCV().fit(X, T, Y)
    assert again.params == first.params and again.scores == first.scores and not searches
    kinematics.KalmanCV().fit(X, T, Y + 1e-4)                    # other targets: searched again
    assert len(searches) == 1
