import numpy as np
import pandas as pd
import pytest

from rlstm_utils import metrics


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


def test_predictions_off_the_globe_still_count():
    e = metrics.point_errors([[2007.0, 293.0, -2e5], [36.0, 120.0, 100.0]], [[47.0, 9.0, 800.0]] * 2)
    assert e["on_globe"].tolist() == [False, True]
    assert np.isfinite(e["j3d_geodesic_m"]).all()
    assert e["j3d_geodesic_m"][0] > 4.0e6            # ~ from 47 N to the pole, and 200 km down
