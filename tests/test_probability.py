"""Per-track uncertainty and the conflict probability: the formula against Monte Carlo, coverage on tracks
with known noise, and steady parallel UAVs that must not alert."""
import json

import numpy as np
import pandas as pd
import pytest

from rlstm_utils.cli import main
from rlstm_utils.feeds import sbs
from rlstm_utils.surveillance import predict, probability
from rlstm_utils.surveillance.conflicts import CAL_LAGS
from rlstm_utils.surveillance.uncertainty import calibrate_spread, scores_at, track_scale

LAT0, LON0 = 36.0, 120.0
KY, KX = 111_000.0, 111_000.0 * np.cos(np.radians(LAT0))


@pytest.mark.parametrize("d_h, d_v, sig_h, sig_v", [
    (0.0, 0.0, 30.0, 10.0),        # head-on, centres meet
    (40.0, 5.0, 30.0, 10.0),       # a near miss
    (80.0, 12.0, 50.0, 20.0),      # crossing with a large spread
    (1200.0, 0.0, 30.0, 10.0),     # steady parallel neighbours 1.2 km apart
])
def test_the_loss_probability_matches_monte_carlo(d_h, d_v, sig_h, sig_v):
    rng = np.random.default_rng(0)
    z = rng.normal(size=(400_000, 3))
    x, y, v = d_h + sig_h * z[:, 0], sig_h * z[:, 1], d_v + sig_v * z[:, 2]
    mc = np.mean((np.hypot(x, y) < 50.0) & (np.abs(v) < 15.0))
    p = probability.loss_probability(np.array(d_h ** 2), np.array(d_v), np.array(sig_h ** 2), np.array(sig_v),
                                     50.0, 15.0)
    assert abs(float(p) - mc) < 4 * np.sqrt(mc * (1 - mc) / len(z)) + 1e-4


def test_a_fast_encounter_between_two_sample_times_is_seen_at_its_closest_approach():
    s = np.array([0.0, 10.0])
    pos = np.zeros((2, 2, 3))
    pos[0, :, 0] = [-200.0, 200.0]                  # a flies east through the origin between the samples
    pos[1, :, 1] = [5.0, 5.0]                       # b hovers 5 m north of it
    sig = np.full((2, 2), 10.0)
    res = probability.probe(pos, s, sig, sig, np.array([[0, 1]]))
    at_cpa = probability.loss_probability(np.array(25.0), np.array(0.0), np.array(200.0), np.array(np.sqrt(200.0)),
                                          50.0, 15.0)
    at_samples = probability.loss_probability(np.array(200.0 ** 2 + 25), np.array(0.0), np.array(200.0),
                                              np.array(np.sqrt(200.0)), 50.0, 15.0)
    assert at_samples < 1e-6 < 0.5 < at_cpa
    assert res["probability"][0] == pytest.approx(float(at_cpa)) and res["t_max"][0] == pytest.approx(5.0)


def _straight(n, seed, noise_h=5.0, noise_v=2.0, dt=2.0, points=60):
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(n):
        speed, heading, x0, y0 = rng.uniform(5, 30), rng.uniform(0, 2 * np.pi), *rng.uniform(-3000, 3000, 2)
        t = np.arange(points) * dt
        x, y, z = x0 + speed * np.sin(heading) * t, y0 + speed * np.cos(heading) * t, 100 + 0 * t
        rows.append(pd.DataFrame({
            "traj_id": f"s{seed}-{k}", "flight_id": f"s{seed}-{k}", "t": t,
            "lat": LAT0 + (y + rng.normal(0, noise_h, points)) / KY,
            "lon": LON0 + (x + rng.normal(0, noise_h, points)) / KX,
            "alt": z + rng.normal(0, noise_v, points),
            "lat_true": LAT0 + y / KY, "lon_true": LON0 + x / KX, "alt_true": z}))
    return pd.concat(rows, ignore_index=True)


def test_a_straight_track_has_a_smaller_scale_than_a_turning_one():
    t = np.arange(15) * 2.0
    straight = np.stack([LAT0 + 10.0 * t / KY, LON0 + 0 * t, 100 + 0 * t], -1)
    turn = np.stack([LAT0 + 300 * np.sin(t / 10) / KY, LON0 + 300 * (1 - np.cos(t / 10)) / KX, 100 + 0 * t], -1)
    tau = np.array([[10.0, 30.0]] * 2)
    sh, sv = track_scale(np.stack([straight, turn]), np.stack([t, t]), tau)
    assert sh[0, 1] < 10 < 5 * sh[0, 1] < sh[1, 1]
    assert (sh[:, 1] > sh[:, 0]).all() and (sv > 0).all()


def test_calibrated_spread_covers_at_its_level_on_tracks_it_was_not_calibrated_on():
    cv = predict.motion("cv")
    spread = calibrate_spread(cv, _straight(60, seed=1), CAL_LAGS, 0.9)
    eh, ev, sh, sv = scores_at(cv, _straight(60, seed=2), CAL_LAGS)
    ch, cvv = spread.factor(np.array(CAL_LAGS))
    for e, scale, c in ((eh, sh, ch), (ev, sv, cvv)):
        for k in range(len(CAL_LAGS)):
            ok = np.isfinite(e[:, k])
            assert ok.sum() >= 500
            assert abs(np.mean(e[ok, k] <= c[k] * scale[ok, k]) - 0.9) <= 0.02, (k, CAL_LAGS[k])


@pytest.fixture(scope="module")
def parallel(tmp_path_factory):
    """Ten UAVs flying steady and parallel 1.2 km apart (none ever within 1 km of another) and one head-on
    pair that loses separation, as SBS text; and the head-on pair's hex idents."""
    root = tmp_path_factory.mktemp("parallel")
    rng = np.random.default_rng(3)
    t = np.arange(0, 240, 2.0)
    rows = []
    for k in range(10):
        for tt in t:
            rows.append((f"lane{k}", tt + rng.uniform(-0.2, 0.2), LAT0 + (1200.0 * k + rng.normal(0, 2.5)) / KY,
                         LON0 + (-3000 + 12.0 * tt + rng.normal(0, 2.5)) / KX, 100 + rng.normal(0, 1)))
    for name, x0, v in (("head_a", -2000.0, 15.0), ("head_b", 2000.0, -15.0)):
        for tt in t:
            rows.append((name, tt + rng.uniform(-0.2, 0.2), LAT0 + (-600 + rng.normal(0, 2.5)) / KY,
                         LON0 + (x0 + v * tt + rng.normal(0, 2.5)) / KX, 100 + rng.normal(0, 1)))
    df = pd.DataFrame(rows, columns=["traj_id", "t", "lat", "lon", "alt"]).sort_values("t")
    df["flight_id"] = df.traj_id
    path = root / "parallel.sbs"
    sbs.write_sbs(df, path)
    ids = sbs.hex_idents(df.traj_id.unique())
    return {"root": root, "sbs": path, "head_on": tuple(sorted((ids["head_a"], ids["head_b"])))}


@pytest.mark.parametrize("options", [(), ("--predictor", "cv"), ("--p-alert", "0.05"),
                                     ("--probe", "radius", "--level", "0")])
def test_steady_parallel_uavs_raise_no_alert_and_the_head_on_pair_does(parallel, options, tmp_path):
    out = tmp_path / "alerts.jsonl"
    code = main(["follow", "--replay", str(parallel["sbs"]), "--alerts", str(out), "--status-every", "0",
                 "--calibration", str(parallel["root"] / "radius.json"), *options])
    assert code == 0
    new = [json.loads(line) for line in out.read_text().splitlines() if '"new"' in line]
    assert {tuple(sorted((a["a"], a["b"]))) for a in new} == {parallel["head_on"]}
    closest = 133.3                                              # the head-on pair meets at t = 133 s
    first = min(pd.Timestamp(a["t"]).timestamp() - sbs.DEFAULT_BASE.timestamp() for a in new)
    assert closest - first >= 15.0, "warned less than 15 s ahead"
    if "radius" not in options:
        assert all(0 < a["probability"] <= 1 for a in new)


def test_the_old_default_radius_alerts_every_neighbouring_pair(parallel, tmp_path):
    """What the default avoids: one error radius at 90 % for every track makes steady neighbours conflict."""
    out = tmp_path / "alerts.jsonl"
    assert main(["follow", "--replay", str(parallel["sbs"]), "--alerts", str(out), "--status-every", "0",
                 "--probe", "radius", "--predictor", "cv", "--level", "0.9",
                 "--calibration", str(parallel["root"] / "r9.json")]) == 0
    pairs = {tuple(sorted((a["a"], a["b"]))) for a in map(json.loads, out.read_text().splitlines())}
    assert len(pairs) >= 9


def test_a_spread_is_calibrated_once_and_then_read_from_the_users_cache(monkeypatch, tmp_path, caplog):
    from rlstm_utils.surveillance import calibration, uncertainty

    calls = []

    def fake(predictor, df, lags, level):
        calls.append(predictor.name)
        return uncertainty.Spread(tuple(lags), (2.0,) * len(lags), (3.0,) * len(lags), level, predictor.name)

    monkeypatch.setenv("RLSTM_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(calibration, "calibrate_spread", fake)
    monkeypatch.setattr(calibration, "calibration_data", lambda n, seed: None)
    kf = predict.motion("kf")
    first, second = calibration.spread_for(kf), calibration.spread_for(kf)
    assert calls == ["kf"] and first == second
    (cached,) = (tmp_path / "cache").rglob("spread_kf_*.json")
    calibration.spread_for(predict.motion("kf", q_h=0.5))                   # other settings: another file
    assert calls == ["kf", "kf"]
    cached.write_text("{not json")                                  # a broken cache file: recalibrated, said
    assert calibration.spread_for(kf) == first and len(calls) == 3 and "broken calibration cache" in caplog.text
    longer = calibration.spread_for(kf, lags=(10.0, 60.0, 120.0))      # other look-aheads: calibrated apart
    assert longer.lags == (10.0, 60.0, 120.0) and len(calls) == 4 and calibration.spread_for(kf) == first
    assert calibration.spread_for(kf, lags=(10.0, 60.0, 120.0)) == longer and len(calls) == 4


def test_pairs_moving_alike_get_their_correlation_and_crossing_ones_none():
    s = np.array([0.0, 2.0, 4.0])
    v = {"east": (10.0, 0.0), "east_slow": (2.0, 0.0), "north": (0.0, 10.0), "west": (-10.0, 0.0), "still": (0.1, 0.0)}
    pos = np.zeros((len(v), 3, 3))
    for k, (vx, vy) in enumerate(v.values()):
        pos[k, :, 0], pos[k, :, 1] = vx * s, vy * s
    pairs = np.array([[0, 0], [0, 1], [0, 2], [0, 3], [4, 4]])
    rho = probability.motion_correlation(pos, s, pairs, 0.8)
    assert rho.tolist() == pytest.approx([0.8, 0.8 * 0.2, 0.0, 0.0, 0.0])
    assert not probability.motion_correlation(pos, s, pairs, 0.0).any()


def test_correlated_errors_make_a_pair_clear_of_the_minima_surer_and_one_inside_them_too():
    s = np.array([0.0, 10.0])
    sig = np.full((2, 2), 30.0)
    for gap, more_likely in ((120.0, False), (20.0, True)):
        pos = np.zeros((2, 2, 3))
        pos[1, :, 0] = gap
        p0, p9 = (probability.probe(pos, s, sig, sig, np.array([[0, 1]]), rho=np.array([r]))["probability"][0]
                  for r in (0.0, 0.9))
        assert (p9 > p0) == more_likely and p0 > 0


def test_a_stacked_pair_climbing_alike_is_surer_apart_with_correlated_errors():
    s = np.array([0.0, 10.0])
    pos = np.zeros((2, 2, 3))
    pos[:, :, 0] = 15.0 * s                          # both fly east at 15 m/s, one 80 m above the other
    pos[1, :, 2] = 80.0
    sig_h, sig_v = np.full((2, 2), 30.0), np.full((2, 2), 30.0)
    pairs = np.array([[0, 1]])
    rho = probability.motion_correlation(pos, s, pairs, 0.9)
    assert rho[0] == pytest.approx(0.9)
    p0, p9 = (probability.probe(pos, s, sig_h, sig_v, pairs, rho=r)["probability"][0] for r in (None, rho))
    assert p9 < p0 / 10


def test_the_non_central_chi_square_without_scipy_stats_is_scipys_to_the_bit():
    """probability.ncx2_cdf_2 stands in for scipy.stats.ncx2.cdf(x, 2, nc) (importing scipy.stats takes ~0.6 s
    in every follow process): equal to the bit, the central case nc = 0 included."""
    from scipy.stats import ncx2

    from rlstm_utils.surveillance.probability import ncx2_cdf_2

    rng = np.random.default_rng(0)
    x = rng.uniform(1e-9, 1e4, 50_000)
    nc = np.where(rng.random(50_000) < 0.1, 0.0, rng.exponential(50.0, 50_000))
    assert np.array_equal(ncx2_cdf_2(x, nc), ncx2.cdf(x, 2, nc))


def _pair_field(seed=0, n=400, s=16, p=20_000):
    """Paths, sigmas and pairs spread over near and far, with a NaN position, a NaN and an infinite sigma."""
    rng = np.random.default_rng(seed)
    pos = rng.normal(0, 200, (n, s, 3)).cumsum(1) * 0.1 + rng.uniform(-3000, 3000, (n, 1, 3))
    sig_h, sig_v = rng.uniform(1, 300, (n, s)), rng.uniform(1, 30, (n, s))
    sig_h[5, 3], sig_h[7], pos[9, 4, 0] = np.nan, np.inf, np.nan
    pairs = np.stack([rng.integers(0, n, p), rng.integers(0, n, p)], 1)
    pairs[:50, 0], pairs[50:100, 1], pairs[100:150, 0] = 5, 7, 9
    rho = rng.uniform(0, 0.9, p) * (rng.uniform(size=p) > 0.5)
    if n >= 400:   # pairs on the test's edge: b held still 50 m + 4 sigmas east of a, an ulp either side
        k = np.arange(300, 400, 2)
        sig_h[k] = sig_h[k + 1] = rng.uniform(5, 50, (len(k), 1))
        edge = 50.0 + 4.0 * np.sqrt(sig_h[k, 0] ** 2 + sig_h[k + 1, 0] ** 2)
        pos[k], pos[k + 1] = 0.0, 0.0
        pos[k + 1, :, 0] = np.nextafter(edge, np.inf * rng.choice([-1, 1], len(k)))[:, None]
        pairs[-len(k):] = np.stack([k, k + 1], 1)
        # and pairs stacked on the vertical edge: b 15 m + 4 vertical sigmas above a, an ulp either side
        k = np.arange(200, 300, 2)
        sig_v[k] = sig_v[k + 1] = rng.uniform(1, 10, (len(k), 1))
        edge = 15.0 + 4.0 * np.sqrt(sig_v[k, 0] ** 2 + sig_v[k + 1, 0] ** 2) * (1 + 1e-9) + 1e-9
        pos[k], pos[k + 1] = 0.0, 0.0
        pos[k + 1, :, 2] = np.nextafter(edge, np.inf * rng.choice([-1, 1], len(k)))[:, None]
        pairs[-2 * len(k):-len(k)] = np.stack([k, k + 1], 1)
    return pos, sig_h, sig_v, pairs, rho


@pytest.mark.parametrize("div", [0.0, 1.0013])
@pytest.mark.parametrize("correlated", [False, True])
def test_the_native_far_pair_test_keeps_the_pairs_numpys_keeps(div, correlated):
    from rlstm_utils.learning import native

    if not native.available():
        pytest.skip("no C compiler: the probe runs NumPy's test")
    pos, sig_h, sig_v, pairs, rho = _pair_field()
    rho = rho if correlated else None
    with np.errstate(invalid="ignore"):                               # inf - inf where a sigma is infinite
        want = probability._near_numpy(pos, sig_h, sig_v, pairs, rho, 50.0, 15.0, div)
    assert 0.05 < want.mean() < 0.95                                 # both kinds are there
    assert 0 < want[-100:].sum() < 100                                # the edges are cut where they lie
    got = native.pairs_near(pos, sig_h, sig_v, pairs, rho, 50.0, 15.0, probability.NEGLIGIBLE_Z, div)
    assert np.array_equal(got, want)


def test_the_pairs_the_probe_leaves_out_are_those_whose_every_point_it_would_give_zero():
    """The far-pair test (horizontal or vertical, segment by segment) leaves out no pair with a probability: the
    probe equals the full computation on every pair, the pairs it leaves out included, to the bit."""
    from rlstm_utils.surveillance.conflicts import relative

    pos, sig_h, sig_v, pairs, rho = _pair_field(2, n=400, p=8_000)
    sig_h[7], sig_h[5, 3], pos[9, 4, 0] = 40.0, 40.0, 0.0                # finite: values to compare
    pos[..., 2] *= 0.1                                                # many pairs near in height too
    s = np.arange(16) * 2.0
    got = probability.probe(pos, s, sig_h, sig_v, pairs, rho=rho)
    a, b = pairs[:, 0], pairs[:, 1]
    vh, sv = probability._variances(sig_h[a], sig_h[b], sig_v[a], sig_v[b], rho)
    full, _ = probability._probe(np.stack(relative(pos, pairs), -1), s, vh, sv, 50.0, 15.0)
    assert (full > 0).sum() > 100 and (probability._near_numpy(pos, sig_h, sig_v, pairs, rho, 50.0, 15.0, 0.0)
                                       .mean() < 0.9)
    assert np.array_equal(got["probability"], full)


def test_a_floor_leaves_every_probability_at_or_above_it_to_the_bit(monkeypatch):
    """The probe skips the non-central chi-square where a bound says a point is below the floor: each pair at or
    above it gets the probability and time it gets without the floor, in either far-pair test."""
    pos, sig_h, sig_v, pairs, rho = _pair_field(1, n=150, p=5_000)
    sig_h[7] = 50.0                                                   # finite sigmas: values to compare
    pos[..., 2] *= 0.02                                               # most pairs level: probabilities to compare
    s = np.arange(16) * 2.0
    full = probability.probe(pos, s, sig_h, sig_v, pairs, rho=rho)
    for native_test in (True, False):
        monkeypatch.setattr(probability, "NATIVE", native_test)
        for floor in (0.005, 0.02):
            part = probability.probe(pos, s, sig_h, sig_v, pairs, rho=rho, floor=floor)
            keep = full["probability"] >= floor
            assert keep.sum() > 20
            assert np.array_equal(part["probability"] >= floor, keep)
            assert np.array_equal(part["probability"][keep], full["probability"][keep])
            assert np.array_equal(part["t_max"][keep], full["t_max"][keep])
