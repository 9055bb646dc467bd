"""Pieces of the surveillance system: SBS round trip, online cleaning, given-time prediction, geometry, alerts."""
import io
import json

import numpy as np
import pandas as pd

from rlstm_utils.feeds import sbs
from rlstm_utils.feeds.sbs import Position
from rlstm_utils.predictors import baselines, kinematics
from rlstm_utils.surveillance import conflicts, predict
from rlstm_utils.surveillance.tracks import Tracks


def test_sbs_round_trip(traj):
    df = pd.concat([traj(traj_id="a"), traj(traj_id="b", lon0=120.01, alt=250.0)])
    recs = list(sbs.parse(sbs.to_sbs(df)))
    pos = [r for r in recs if isinstance(r, Position)]
    assert len(pos) == len(df) and len({r.hex for r in pos}) == 2
    assert {r.callsign for r in recs if isinstance(r, sbs.Callsign)} == {"A", "B"}
    assert max(abs(r.alt - (100.0 if r.lon < 120.005 else 250.0)) for r in pos) < 0.2   # whole feet
    assert pos[1].t - pos[0].t == 0.0 and pos[2].t - pos[0].t == 2.0


def test_sbs_geometric_altitude_and_bytes():
    line = b"MSG,3,1,1,4ac8b3,1,2026/12/14,00:32:38.123,2026/12/14,00:32:38.200,,1000H,,,36.5,-120.25,,,,,,0\r\n"
    (p,) = sbs.parse([line])
    assert p.hex == "4AC8B3" and abs(p.alt - 304.8) < 1e-9 and p.lon == -120.25
    assert conflicts.iso(p.t) == "2026-12-14T00:32:38.123Z"


def test_online_cleaning_rules():
    tr = Tracks()
    base = 1_767_225_600.0
    reports = [(0, 36.0, 100), (2, 36.0001, 100), (2, 36.0002, 100), (1, 36.0002, 100),   # duplicate, backwards
               (4, 36.0001, 100),                                                        # repeated: a hover
               (6, 36.1, 100),                                                           # spike (1.1 km in 2 s)
               (8, 36.0003, 100), (30, 36.0004, 100)]                                    # gap restarts
    kept = [tr.add(Position("ABCDEF", base + t, lat, 120.0, alt)) for t, lat, alt in reports]
    assert [k is not None for k in kept] == [True, True, False, False, True, False, True, True]
    assert dict(tr.skipped) == {"duplicate_time": 1, "backwards_time": 1, "spike": 1}
    assert tr.events["gap"] == 1 and tr.points([0])[0] == 1
    assert tr.add(Position("ABCDEF", base + 31, 95.0, 120.0, 100)) is None
    assert tr.add(Position("ABCDEF", base + 32, float("nan"), 120.0, 100)) is None
    assert tr.add(Position("ABCDEF", base + 33, 36.0, 120.0, float("inf"))) is None
    assert tr.skipped["missing"] == 1 and tr.skipped["non_finite"] == 1       # the names cleaning.py logs
    assert tr.expire(base + 200) == ["ABCDEF"] and len(tr) == 0


def test_predict_at_matches_motion_model_at_mean_interval(traj):
    df = traj(n=20)
    X = df[["lat", "lon", "alt"]].to_numpy()[None, :15]
    T = df.t.to_numpy()[None, :15]
    for name in ("cv", "kf"):
        model = baselines.PHYSICS[name](horizon=2)
        tau = kinematics.future_times(T - T[:, -1:], 2)
        np.testing.assert_allclose(predict.predict_at(model, X, T, tau), model.predict(X, T), atol=1e-9)
    out = predict.motion("cv").predict_at(X, T, np.array([[30.0]]))
    assert abs((out[0, 0, 0] - X[0, -1, 0]) * 111_000 - 300) < 5     # 10 m/s north for 30 s


def test_detect_head_on_and_parallel():
    s = np.arange(0.0, 31.0, 2.0)
    a = np.stack([10.0 * s, np.zeros_like(s), np.full_like(s, 100)], -1)
    b = np.stack([400 - 10.0 * s, np.full_like(s, 20.0), np.full_like(s, 105)], -1)
    c = np.stack([10.0 * s, np.full_like(s, 300.0), np.full_like(s, 100)], -1)
    pos = np.stack([a, b, c])
    zero = np.zeros((3, len(s)))
    res = conflicts.detect(pos, s, zero, zero, np.array([[0, 1], [0, 2]]))
    assert res["conflict"].tolist() == [True, False]
    # |dx| < sqrt(50^2 - 20^2) = 45.8 m: closing at 20 m/s from 400 m -> t_in = (400 - 45.8) / 20
    assert abs(res["t_in"][0] - (400 - np.sqrt(50 ** 2 - 20 ** 2)) / 20) < 1e-6
    assert abs(res["t_cpa"][0] - 20.0) < 1e-6 and abs(res["h_cpa"][0] - 20) < 1e-6 and res["v_cpa"][0] == 5
    big = np.full((3, len(s)), 130.0)
    assert conflicts.detect(pos, s, big, zero, np.array([[0, 2]]))["conflict"].tolist() == [True]


def test_calibrate_radius_is_the_conformal_quantile():
    e = np.arange(1.0, 100.0)[:, None] * [1, 2]
    np.testing.assert_allclose(conflicts.calibrate_radius(e, 0.9), [90.0, 180.0])
    assert np.isinf(conflicts.calibrate_radius(np.ones((5, 1)), 0.9)[0])


def test_alert_life_cycle():
    out = io.StringIO()
    book = conflicts.AlertBook(conflicts.AlertConfig(update_s=4, close_after_s=6), out)
    c = {"a": "B", "b": "A", "sub_airspace": "0,0", "time_to_conflict_s": 20.0, "predicted_horizontal_m": 10.0,
             "predicted_vertical_m": 2.0, "predictor": "cv"}
    states = []
    for t in range(0, 10, 2):
        states += [r["state"] for r in book.observe(float(t), [dict(c, t=float(t))])]
    for t in range(10, 20, 2):
        states += [r["state"] for r in book.observe(float(t), [])]
    assert states == ["new", "update", "update", "closed"]
    recs = [json.loads(line) for line in out.getvalue().splitlines()]
    assert {r["a"] for r in recs} == {"A"} and len({r["id"] for r in recs}) == 1
    assert recs[0]["t"] == "1970-01-01T00:00:00.000Z"


def test_one_reports_metres_per_degree_are_those_of_an_array_of_them():
    from rlstm_utils.surveillance.tracks import metres_per_degree

    lat = np.random.default_rng(3).uniform(-89.9, 89.9, 2000)
    north, east = metres_per_degree(lat)
    one = np.array([metres_per_degree(float(v)) for v in lat])
    np.testing.assert_array_max_ulp(one[:, 0], north, maxulp=1)
    np.testing.assert_array_max_ulp(one[:, 1], east, maxulp=1)
