"""``evaluate --horizons``: the truth rule, causality, one scored set for every predictor, and the command
end to end on a tiny file (constant velocity only, for time; the learned default, trained on first use, is run
with --horizons from a fresh clone in tests/test_cli.py)."""
import numpy as np
import pandas as pd
import pytest

from rlstm_utils.cli import main
from rlstm_utils.core import validate
from rlstm_utils.core.errors import ConfigError
from rlstm_utils.data.windows import make_windows
from rlstm_utils.predictors import kinematics
from rlstm_utils.studies import horizons
from rlstm_utils.surveillance import predict


def _cv():
    return predict.MotionPredictor(kinematics.ConstantVelocity(m=4))


def test_the_truth_rule_on_a_hand_made_track():
    times = np.array([0.0, 2.0, 4.0, 10.0, 12.0])
    pts = np.array([[47.0, 8.0, 100.0], [47.001, 8.0, 110.0], [47.002, 8.0, 120.0], [47.005, 8.0, 150.0],
                    [47.006, 8.0, 160.0]])
    q = np.array([2.3, 3.0, 7.0, 12.4, 13.0, 1.6])
    Y, status = horizons.truth_at(times, pts, q)
    assert status.tolist() == [horizons.EXACT, horizons.INTERPOLATED, horizons.GAP, horizons.EXACT,
                               horizons.PAST_END, horizons.EXACT]
    assert Y[0].tolist() == pts[1].tolist() and Y[3].tolist() == pts[4].tolist() and Y[5].tolist() == pts[1].tolist()
    np.testing.assert_allclose(Y[1], [47.0015, 8.0, 115.0])                   # halfway between 2 s and 4 s
    assert np.isnan(Y[2]).all() and np.isnan(Y[4]).all()                       # a 6 s gap, past the end


def test_interpolation_takes_the_short_way_across_the_antimeridian():
    Y, status = horizons.truth_at([0.0, 4.0], [[10.0, 179.9995, 50.0], [10.0, -179.9995, 50.0]], [2.0])
    assert status[0] == horizons.INTERPOLATED and abs(abs(Y[0, 1]) - 180.0) < 1e-9


def test_points_without_truth_are_counted_per_look_ahead(traj):
    df = traj(n=40, dt=2.0)
    df.loc[df.index >= 30, "t"] += 20.0                                        # a 22 s gap after report 30
    win = make_windows(df, 15, 2, partial=True)
    out = horizons.table([_cv()], win, (3.0, 30.0))
    _, status = horizons.targets(win, (3.0, 30.0))
    for k, row in enumerate(out.itertuples()):
        assert row.n_points == (status[:, k] <= horizons.INTERPOLATED).sum() == row.n_exact + row.n_interpolated
        assert row.n_points + row.n_gap + row.n_past_end == len(win)
    # 3 s ahead: the windows ending 2 and 4 s before the gap fall in it; the last window (96 s) is past the end (98 s)
    assert out.n_gap.tolist()[0] == 2 and out.n_past_end.tolist()[0] == 1
    assert out.n_gap.tolist()[1] > 2 and out.n_past_end.tolist()[1] > 1


def test_a_prediction_made_at_t_does_not_see_reports_after_t(traj):
    df = traj(n=40, dt=2.0)
    later = df.copy()
    later.loc[later.index >= 25, "lat"] += 0.01                                # move every report after point 25
    a, b = make_windows(df, 15, 2, partial=True), make_windows(later, 15, 2, partial=True)
    before = a.t <= 25
    for p in (_cv(), predict.MotionPredictor(kinematics.KalmanCV())):
        pa, pb = horizons.predictions(p, a, (10.0, 60.0)), horizons.predictions(p, b, (10.0, 60.0))
        assert np.array_equal(pa[before], pb[before]) and not np.allclose(pa[~before], pb[~before])


class _Learner:
    """A predictor that learns per track from the windows it is shown (as ``follow``'s online mixture does):
    it predicts the last report moved north by the number of windows of that track it has seen."""

    kind, window, name = "learned", 15, "learner"

    def reset(self):
        self.seen = {}

    def update(self, ids, X, T):
        self.ids = ids
        for i in ids:
            self.seen[i] = self.seen.get(i, 0) + 1

    def predict_at(self, X, T, tau):
        out = np.repeat(X[:, -1:], tau.shape[1], 1).astype(float)
        out[..., 0] += 1e-5 * np.array([self.seen[i] for i in self.ids])[:, None]
        return out


def test_a_learner_is_replayed_in_time_order_whatever_the_order_of_the_rows(traj):
    df = pd.concat([traj(n=30, traj_id="a"), traj(n=25, traj_id="b", lon0=121.0)])
    win = make_windows(df, 15, 2, partial=True)
    win = win.subset(np.random.default_rng(0).permutation(len(win)))
    moved = horizons.predictions(_Learner(), win, (10.0,))[:, 0, 0] - win.X[:, -1, 0]
    rank = win.t - 16                                                          # 1 at the first window
    np.testing.assert_allclose(moved, 1e-5 * rank)


class _Sometimes:
    """Constant velocity that has no prediction (NaN) for every other window."""

    kind, name = "motion", "sometimes"

    def predict_at(self, X, T, tau):
        out = _cv().predict_at(X, T, tau)
        out[::2] = np.nan
        return out


def test_every_predictor_is_scored_on_the_same_points_and_cv_is_exact_on_a_straight_track(traj):
    df = pd.concat([traj(n=60, traj_id="a", dt=1.0), traj(n=50, traj_id="b", dt=3.0, v_north=-20.0, lon0=121.0)])
    win = make_windows(df, 15, 2, partial=True)
    radii = {"cv": ([1.0, 1.0, 1.0], [1.0, 1.0, 1.0])}
    out = horizons.table([_cv(), predict.MotionPredictor(kinematics.ConstantAcceleration(m=8)), _Sometimes()], win,
                         (10.0, 30.0, 60.0), radii)
    assert out.groupby("horizon_s").n_points.nunique().eq(1).all() and (out.n_points > 0).all()
    some = out[out.model == "sometimes"]                     # its missing predictions: counted, not a smaller set
    assert (some.n_invalid > 0).all() and (out[out.model != "sometimes"].n_invalid == 0).all()
    cv = out[out.model == "cv"]
    # ~0: centimetres horizontally; vertically the tangent plane leaves the globe by d^2 / 2R (0.11 m at 1.2 km)
    assert (cv.p90_h_m < 0.05).all() and (cv.p90_v_m < 0.2).all() and (out[out.model == "ca"].p90_3d_m > 0).all()
    assert (cv.coverage_h == 1.0).all() and (cv.coverage_v == 1.0).all()
    assert out[out.model == "ca"].coverage_h.isna().all()                      # no radii: no coverage


@pytest.mark.parametrize("text", ["0", "1e308", "abc", "10,10", "nan", "-5", "10,,30", ""])
def test_bad_horizons_are_refused_with_the_range(text):
    with pytest.raises(ConfigError, match="> 0 and <= 600"):
        validate.horizons(text)


def test_evaluate_horizons_end_to_end(traj, tmp_path, capsys):
    csv = tmp_path / "mine.csv"
    pd.concat([traj(n=40, traj_id="a"), traj(n=30, traj_id="b", v_north=-8.0)]).to_csv(csv, index=False)
    for bad in ("0", "1e308", "abc"):
        code = main(["evaluate", "--data", str(csv), "--out", str(tmp_path / "o"), "--models", "cv",
                     "--horizons", bad])
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and "--horizons must be" in err and "<= 600" in err
        assert not (tmp_path / "o").exists()
    assert main(["evaluate", "--data", str(csv), "--out", str(tmp_path / "o"), "--models", "lstm",
                 "--horizons", "10"]) == 2 and "has none of them" in capsys.readouterr().err
    code = main(["evaluate", "--data", str(csv), "--out", str(tmp_path / "o"), "--models", "cv",
                 "--horizons", "30,10"])
    printed = capsys.readouterr().out
    assert code == 0 and "coverage_h" in printed
    table = pd.read_csv(tmp_path / "o" / "horizons.csv")
    assert list(table.columns) == list(horizons.COLUMNS)
    assert table.model.tolist() == ["cv", "cv"] and table.horizon_s.tolist() == [10.0, 30.0]
    assert table.coverage_h.between(0, 1).all() and (table.radius_h_m > 0).all()
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["cleaning_log.csv", "horizons.csv",
                                                                  "predictions.csv", "run.json", "summary.csv"]
    # the same --out again, without --horizons: no stale horizons.csv is left beside the new results
    assert main(["evaluate", "--data", str(csv), "--out", str(tmp_path / "o"), "--models", "cv",
                 "--overwrite"]) == 0
    assert not (tmp_path / "o" / "horizons.csv").exists()


def test_the_look_ahead_network_alone_is_scored_at_its_horizons(traj, tmp_path, capsys, monkeypatch):
    """--models lookahead --horizons: the network alone, in horizons.csv (no model predicts the next reports, so
    there is no predictions.csv or summary.csv); without --horizons it is one line saying what to add. (Its radii
    calibrated on 4 simulated flights here instead of 40: what is checked is the wiring.)"""
    from rlstm_utils.cli import main
    from rlstm_utils.data import simulate
    from rlstm_utils.surveillance import calibration

    monkeypatch.setattr(calibration, "calibration_data", lambda: simulate.simulate(4, seed=1000))
    csv = tmp_path / "t.csv"
    traj(60).to_csv(csv, index=False)
    assert main(["evaluate", "--data", str(csv), "--out", str(tmp_path / "o"), "--models", "lookahead"]) == 2
    err = capsys.readouterr().err
    assert "--models lookahead needs --horizons" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert main(["evaluate", "--data", str(csv), "--out", str(tmp_path / "o"), "--models", "lookahead",
                 "--horizons", "10,30"]) == 0
    table = pd.read_csv(tmp_path / "o" / "horizons.csv")
    assert table.model.tolist() == ["lookahead", "lookahead"] and table.horizon_s.tolist() == [10.0, 30.0]
    assert table.mean_3d_m.notna().all()
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["cleaning_log.csv", "horizons.csv", "run.json"]
