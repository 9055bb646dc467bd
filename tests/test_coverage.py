"""Coverage of the probe's spreads per pattern, on straight tracks with known Gaussian noise."""
import numpy as np
import pandas as pd
import pytest

from rlstm_utils.encounters import coverage
from rlstm_utils.surveillance import predict, uncertainty


def tracks(seed, n=30, points=30, noise_m=3.0):
    """Straight, steady tracks (5-15 m/s) reporting every ~2 s with Gaussian position noise of ``noise_m``."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        t = np.arange(points) * 2.0 + rng.uniform(0, 0.5, points)
        vx, vy = rng.uniform(5, 15, 2)
        lat, lon = 36 + vy * t / 111_000, 120 + vx * t / 89_900
        e = rng.normal(0, noise_m, (3, points))
        rows.append(pd.DataFrame(dict(traj_id=f"s{i}", flight_id=f"s{i}", t=t, lat=lat + e[1] / 111_000,
                                      lon=lon + e[0] / 89_900, alt=100 + e[2] / 3, lat_true=lat, lon_true=lon,
                                      alt_true=100.0, mission="a" if i % 2 else "b")))
    return pd.concat(rows, ignore_index=True)


@pytest.fixture(scope="module")
def spread():
    return uncertainty.calibrate_spread(predict.motion("cv"), tracks(1), (10.0, 20.0), 0.9)


def test_a_spread_calibrated_on_like_flights_covers_its_level_per_pattern(spread):
    out = coverage.by_pattern(predict.motion("cv"), tracks(2), (10.0, 20.0), spread, min_points=250)
    assert set(out.mission) == {"a", "b", "all"} and (out.n >= 250).all()
    assert out.coverage_h.between(0.84, 0.96).all() and out.coverage_v.between(0.84, 0.96).all()


def test_the_scale_is_the_tracks_own_and_the_factor_sets_the_level(spread):
    cv = predict.motion("cv")
    noisy = coverage.by_pattern(cv, tracks(2, noise_m=9.0), (10.0,), spread, min_points=250)
    assert noisy.coverage_h.between(0.82, 0.96).all()          # three times the noise: still covered
    half = uncertainty.Spread(spread.lags, tuple(0.5 * np.array(spread.horizontal)), spread.vertical, spread.level,
                              spread.predictor)
    assert (coverage.by_pattern(cv, tracks(2), (10.0,), half, min_points=250).coverage_h < 0.75).all()


def test_small_cells_get_a_count_but_no_coverage(spread):
    out = coverage.by_pattern(predict.motion("cv"), tracks(3, n=4), (10.0,), spread)
    assert (out.n > 0).all() and out.coverage_h.isna().all()
