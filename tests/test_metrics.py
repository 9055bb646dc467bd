import numpy as np
import pandas as pd
import pytest

from rlstm_utils.studies import metrics


def test_point_errors_hand_computed():
    # 0.0001 deg north, 0.0002 deg east, 2 m high, at 36 N
    e = metrics.point_errors([[36.0001, 120.0002, 102.0]], [[36.0, 120.0, 100.0]])
    assert e["jx_deg"][0] == pytest.approx(1e-4) and e["jz_m"][0] == pytest.approx(2.0)
    # printed eq. 4: the degree terms vanish, leaving |Jz|
    assert e["j3d_printed"][0] == pytest.approx(2.0, abs=1e-9)
    # intended: 11.41 m north, 17.98 m east, 2 m up
    assert e["j3d_paper_m"][0] == pytest.approx(np.sqrt(11.41 ** 2 + 17.98 ** 2 + 4), rel=1e-6)
    # geodesic at 36 N: 1e-4 deg lat = 11.096 m, 2e-4 deg lon = 18.033 m
    assert e["north_m"][0] == pytest.approx(11.096, abs=0.01)
    assert e["east_m"][0] == pytest.approx(18.033, abs=0.01)
    assert e["j3d_geodesic_m"][0] == pytest.approx(np.sqrt(11.096 ** 2 + 18.033 ** 2 + 4), abs=0.02)


def table():
    rows = []
    for rep, offset in [(0, 1.0), (1, 3.0)]:
        for t in (17, 18):
            for step, err in [(1, 2.0), (2, 4.0)]:
                rows.append(dict(model="m", repeat=rep, traj_id="a", t=t, step=step,
                                 j3d_geodesic_m=err + offset, north_m=err, east_m=-err, up_m=7.0, jz_m=1.0))
    return pd.DataFrame(rows)


def test_two_step_mean_is_eq8():
    two = metrics.two_step_mean(table())
    assert two.j3d_geodesic_m.tolist() == [4.0, 4.0, 6.0, 6.0]


def test_repeat_summary_mean_std_and_interval():
    s = metrics.repeat_summary(table()).iloc[0]
    assert s["mean"] == 5.0 and s["std"] == pytest.approx(np.sqrt(2))
    half = 12.706204736 * np.sqrt(2) / np.sqrt(2)          # t(0.975, 1) * std / sqrt(n)
    assert s.ci_high - s["mean"] == pytest.approx(half, rel=1e-6)
    assert s.repeats == 2 and s.predictions == 8


def test_axis_summary_mae_rmse_bias():
    a = metrics.axis_summary(table()).iloc[0]
    assert a.mae_north == 3.0 and a.bias_north == 3.0 and a.bias_east == -3.0
    assert a.rmse_north == pytest.approx(np.sqrt(10))
    assert a.mae_up == 1.0                 # z is the altitude difference Jz, not the ENU up component
    assert a.median_3d == 5.0


def test_invalid_predictions_are_nan_and_counted_not_averaged():
    e = metrics.point_errors([[2007.0, 293.0, -2e5], [36.0, 120.0, 100.0], [np.nan, 8.0, 1.0],
                              [47.0, np.inf, 800.0], [47.0, 9.0, 1e300]], [[47.0, 9.0, 800.0]] * 5)
    assert e["on_globe"].tolist() == [False, True, False, False, False]
    for k, v in e.items():
        if k != "on_globe":
            assert np.isnan(v[[0, 2, 3, 4]]).all() and np.isfinite(v[1]), k
    t = table()
    bad = t.copy()
    bad.loc[0, ["j3d_geodesic_m", "north_m", "east_m", "up_m", "jz_m"]] = np.nan
    a = metrics.axis_summary(bad).iloc[0]
    assert a.invalid == 1 and np.isfinite(a.mae_north) and a.mae_north == np.abs(t.north_m[1:]).mean()
    s = metrics.summary_table(bad).iloc[0]
    assert s.invalid == 1 and np.isfinite(s["J3d mean (m)"])
    assert metrics.repeat_summary(bad).iloc[0].invalid == 1
    assert metrics.two_step_mean(bad).invalid.tolist() == [1, 0, 0, 0]


def test_valid_predictions_score_exactly_as_before():
    """For on-globe predictions the errors are those of the plain formulas (no placeholder path)."""
    rng = np.random.default_rng(0)
    true = np.column_stack([rng.uniform(-80, 80, 50), rng.uniform(-180, 180, 50), rng.uniform(0, 3000, 50)])
    pred = true + rng.normal(0, [0.01, 0.01, 20], (50, 3))
    e = metrics.point_errors(pred, true)
    from rlstm_utils.data import geo
    lon = (pred[:, 1] + 180) % 360 - 180
    east, north, up = geo.geodetic_to_enu(pred[:, 0], lon, pred[:, 2], true[:, 0], true[:, 1], true[:, 2])
    assert e["on_globe"].all()
    np.testing.assert_array_equal(e["j3d_geodesic_m"], np.sqrt(east ** 2 + north ** 2 + up ** 2))
    t = table()
    assert metrics.axis_summary(t).iloc[0].invalid == 0
    assert metrics.summary_table(t).iloc[0]["J3d mean (m)"] == 5.0
