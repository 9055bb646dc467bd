import numpy as np

from rlstm_utils.data import geo
from rlstm_utils.predictors import baselines, imm, kinematics


def windows_from_enu(P, T, lat0=36.0, lon0=120.0):
    lat, lon, alt = geo.enu_to_geodetic(P[..., 0], P[..., 1], P[..., 2], lat0, lon0, 0.0)
    return np.stack([lat, lon, alt], -1), T


def turn(t, speed=15.0, rate=0.1, heading=0.3):
    """An exact coordinated turn (anticlockwise for rate > 0) through the origin, climbing 1 m/s."""
    a = heading + rate * t
    return np.stack([speed / rate * (np.sin(a) - np.sin(heading)),
                     -speed / rate * (np.cos(a) - np.cos(heading)), 1.0 * t], -1)


def errors_m(pred, P_true, T):
    truth, _ = windows_from_enu(P_true, T)
    e, n, u = geo.geodetic_to_enu(pred[..., 0], pred[..., 1], pred[..., 2],
                                  truth[..., 0], truth[..., 1], truth[..., 2])
    return np.sqrt(e ** 2 + n ** 2 + u ** 2)


def explicit_F(w, dt):
    if w == 0:
        B, A = dt * np.eye(2), np.eye(2)
    else:
        s, c = np.sin(w * dt), np.cos(w * dt)
        B, A = np.array([[s, c - 1], [1 - c, s]]) / w, np.array([[c, -s], [s, c]])
    return np.block([[np.eye(2), B], [np.zeros((2, 2)), A]])


def test_imm_matches_filterpy_step_by_step():
    from filterpy.kalman import IMMEstimator, KalmanFilter

    rng = np.random.default_rng(0)
    omega, q, r, p, v0 = 0.15, 0.8, 4.0, 0.1, 30.0
    rates, trans = [0.0, omega, -omega], imm.markov(p)
    W, tf = 15, np.array([2.5, 5.0])
    tau = np.cumsum(rng.uniform(1.5, 3.5, (3, W)), 1)
    tau -= tau[:, -1:]
    z = np.stack([turn(tau[i] + 40, 12, (-1) ** i * 0.1)[:, :2] + rng.normal(0, r, (W, 2)) for i in range(3)])
    s = imm.imm_init(z[:, 0], r, v0)
    banks = []
    for zi in z:
        filters = []
        for _ in rates:
            kf = KalmanFilter(dim_x=4, dim_z=2)
            kf.x = np.array([[zi[0, 0]], [zi[0, 1]], [0.0], [0.0]])
            kf.P = np.diag([r ** 2, r ** 2, v0 ** 2, v0 ** 2])
            kf.H, kf.R = np.eye(2, 4), r ** 2 * np.eye(2)
            filters.append(kf)
        banks.append(IMMEstimator(filters, np.ones(3) / 3, trans))
    for k in range(1, W):
        dt = tau[:, k] - tau[:, k - 1]
        s = imm.imm_step(s, z[:, k], dt, np.array(rates), q, r, trans)
        for i, bank in enumerate(banks):
            for w, kf in zip(rates, bank.filters):
                kf.F = explicit_F(w, dt[i])
                kf.Q = q * np.kron([[dt[i] ** 3 / 3, dt[i] ** 2 / 2], [dt[i] ** 2 / 2, dt[i]]], np.eye(2))
            bank.predict()
            bank.update(z[i, k][:, None])
            np.testing.assert_allclose(s.mu[i], bank.mu, rtol=1e-6, atol=1e-12)
            np.testing.assert_allclose(s.x[i], np.stack([kf.x[:, 0] for kf in bank.filters]), rtol=1e-6, atol=1e-9)
            np.testing.assert_allclose(s.P[i], np.stack([kf.P for kf in bank.filters]), rtol=1e-6, atol=1e-9)
    ours = imm.imm_predict(s, np.tile(tf, (3, 1)), omega, p)
    for i, bank in enumerate(banks):
        ref = [(bank.mu @ np.linalg.matrix_power(trans, h + 1)) @ np.stack(
            [(explicit_F(w, t) @ kf.x)[:2, 0] for w, kf in zip(rates, bank.filters)]) for h, t in enumerate(tf)]
        np.testing.assert_allclose(ours[i], ref, rtol=1e-6)


def test_imm_beats_cv_on_a_turn_and_is_exact_on_a_line():
    rng = np.random.default_rng(2)
    T = np.cumsum(rng.uniform(2, 3, (20, 15)), 1)
    T -= T[:, :1]
    dt = -(T[:, :1] - T[:, -1:]) / 14 * np.arange(1, 3)           # predictors' future times
    settings = {"omega": 0.1, "q_h": 0.01, "r_h": 1.0, "p_switch": 0.001, "q_v": 0.01, "r_v": 1.0}
    X, _ = windows_from_enu(turn(T), T)
    err_imm = errors_m(baselines.PHYSICS["imm"](**settings).predict(X, T), turn(T[:, -1:] + dt), T)
    err_cv = errors_m(kinematics.ConstantVelocity(m=4).predict(X, T), turn(T[:, -1:] + dt), T)
    assert err_imm.max() < 0.3 and err_imm.mean() < err_cv.mean() / 10
    v = np.array([9.0, -4.0, 1.0])
    X, _ = windows_from_enu(T[..., None] * v, T)
    err = errors_m(imm.IMM(**settings).predict(X, T), (T[:, -1:] + dt)[..., None] * v, T)
    assert err.max() < 0.3


def test_fit_picks_turn_settings_from_the_grid():
    rng = np.random.default_rng(3)
    T = np.tile(np.arange(17) * 2.0, (300, 1)) + rng.uniform(0, 100, (300, 1))
    rate = rng.choice([-0.1, 0.1], (300, 1))
    P = turn(T, 15.0, rate, rng.uniform(0, 6, (300, 1))) + rng.normal(0, 2, (300, 17, 3)) * [1, 1, 0.3]
    X, T = windows_from_enu(P, T)
    model = imm.IMM().fit(X[:, :15], T[:, :15], X[:, 15:])
    assert set(model.params) == set(imm.IMM.grid)
    assert all(v in imm.IMM.grid[k] for k, v in model.params.items())
    assert model.params["omega"] == 0.1 and not hasattr(model, "_memo")


def test_repeated_prediction_is_remembered_not_shared():
    """A live service asks the IMM twice for the same windows (expert and prior): the second answer is
    the first one's values, in its own array; other windows or settings are computed afresh."""
    rng = np.random.default_rng(5)
    P = rng.normal(0, 100, (4, 15, 3)).cumsum(1)
    tau = np.cumsum(rng.uniform(1.5, 2.5, (4, 15)), 1)
    tau -= tau[:, -1:]
    tf = np.tile([2.0, 4.0], (4, 1))
    model = imm.IMM()
    first = model._predict_local(P, tau, tf)
    first[:] = 0.0                                    # the caller's array: not the remembered one
    again = imm.IMM()._predict_local(P, tau, tf)
    assert np.array_equal(again, model._filter_and_predict(P, tau, tf, model.params))
    moved = P.copy()
    moved[0, -1, 0] += 50.0
    assert not np.array_equal(imm.IMM()._predict_local(moved, tau, tf)[0], again[0])
    other = imm.IMM(**{**model.params, "q_h": 10.0})._predict_local(P, tau, tf)
    assert not np.array_equal(other, again)


def test_native_imm_filter_agrees_with_the_numpy_steps():
    """The kernels' IMM (float64, window by window) against the NumPy steps over all windows: the same
    equations, so they agree to rounding, on irregular intervals and with a window that does not move."""
    import pytest

    from rlstm_utils.learning import native

    rng = np.random.default_rng(3)
    M, W = 200, 15
    tau = np.cumsum(rng.uniform(0.5, 3.5, (M, W)), 1)
    tau -= tau[:, -1:]
    z = np.cumsum(rng.normal(0, 20, (M, W, 2)), 1)
    z[0] = z[0, 0]                                     # hovering: no motion at all
    got = native.imm_filter(z, tau, imm.turn_rates(0.1), imm.markov(0.05), 0.5, 3.0, 30.0)
    if got is None:
        pytest.skip("native kernels unavailable")
    ref = imm.imm_filter_numpy(z, tau, 0.1, 0.5, 3.0, 0.05)
    for a, b in zip(got, (ref.x, ref.P, ref.mu)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * np.abs(b).max())
    assert np.isfinite(got[0]).all() and np.allclose(got[2].sum(1), 1.0)
