import numpy as np
import pandas as pd
import pytest
from conftest import make_traj

from rlstm_utils.core.errors import DataError
from rlstm_utils.data import cleaning, normalise, simulate, split


def corpus():
    # 40 flights with 1-3 trajectories each
    parts, k = [], 0
    for f in range(40):
        for p in range(1 + f % 3):
            parts.append(make_traj(30 + (k % 5), traj_id=f"f{f}-{p}", flight_id=f"f{f}"))
            k += 1
    return pd.concat(parts, ignore_index=True)


def test_split_by_flight_has_no_leak_and_paper_counts():
    sp = split.split_by_flight(corpus(), n_train=40, n_test=7, seed=3)
    split.check_no_leak(sp)
    assert (sp.role == "train").sum() == 40
    assert sp.paper_test.sum() == 7 and sp.extended_test.sum() >= 7
    assert sorted(sp.test_name[sp.paper_test]) == sorted(f"T{i}" for i in range(1, 8))
    assert set(sp.flight_id[sp.role == "train"]).isdisjoint(sp.flight_id[sp.extended_test])


def test_split_is_deterministic():
    a = split.split_by_flight(corpus(), n_train=40, seed=1)
    assert a.equals(split.split_by_flight(corpus(), n_train=40, seed=1))
    assert not a.equals(split.split_by_flight(corpus(), n_train=40, seed=2))


def test_leak_check_catches_a_shared_flight():
    sp = split.split_by_flight(corpus(), n_train=40, seed=0)
    test_flight = sp.flight_id[sp.extended_test].iloc[0]
    sp.loc[sp.index[(sp.flight_id == test_flight)][0], "role"] = "train"
    with pytest.raises(DataError, match="both"):
        split.check_no_leak(sp)


def test_uav_sim_gives_the_papers_67_and_7(uav_sim_corpus):
    df, _ = cleaning.clean(uav_sim_corpus)                      # simulate.simulate()
    sp = split.split_by_flight(df)
    assert (sp.role == "train").sum() == 67 and sp.paper_test.sum() == 7


def test_test_only_missions_extend_the_test_set_and_change_nothing_else(uav_sim_corpus):
    """uav-sim's extra missions: the first 74 are the same, the split's training set and T1..T7 too."""
    base, more = uav_sim_corpus, simulate.simulate(74, seed=0, extra_test=6)     # base: simulate.simulate(74, seed=0)
    assert set(more.traj_id[more.test_only]) == {f"sim-{i:03d}" for i in range(74, 80)}
    assert base.drop(columns="test_only").equals(more[~more.test_only].drop(columns="test_only").reset_index(drop=True))
    cfg = cleaning.CleaningConfig(thin_every=1)
    c0, c1 = cleaning.clean(base, cfg)[0], cleaning.clean(more, cfg)[0]
    s0 = split.split_by_flight(c0)
    s1 = split.split_by_flight(c1, test_only=c1.flight_id[c1.test_only].unique())
    same = s1.merge(s0, on="traj_id", suffixes=("", "_74"))
    assert len(same) == len(s0)
    assert (same.role == same.role_74).all() and (same.test_name == same.test_name_74).all()
    extra = s1[~s1.traj_id.isin(s0.traj_id)]
    assert len(extra) >= 6 and extra.extended_test.all() and (extra.role == "test").all()
    assert not extra.paper_test.any()
    split.check_no_leak(s1)


def test_zscore_round_trip_and_json(tmp_path):
    df = simulate.simulate(5, seed=0)
    s = normalise.ZScore.fit(df)
    x = df[["lat", "lon", "alt"]].to_numpy()
    z = s.transform(x)
    assert np.allclose(z.mean(0), 0) and np.allclose(z.std(0), 1)
    assert np.abs(s.inverse(z) - x).max() < 1e-9
    s.save(tmp_path / "s.json")
    assert normalise.ZScore.load(tmp_path / "s.json") == s


def test_zscore_is_fitted_on_what_it_is_given_only():
    train, test = make_traj(30, lat0=36.0), make_traj(30, lat0=37.0)
    s = normalise.ZScore.fit(train)
    assert s.mean[0] == pytest.approx(train.lat.mean())
    assert s.transform(test[["lat", "lon", "alt"]].to_numpy())[:, 0].mean() > 10


def test_history_frame_uses_only_the_past(tmp_path):
    pts = make_traj(40)[["lat", "lon", "alt"]].to_numpy()
    f = normalise.HistoryZScore()
    a = f.windows(pts)
    changed = pts.copy()
    changed[30:] += [0.01, 0.01, 50.0]                  # a different future
    b = f.windows(changed)
    k = 30 - 15                                         # windows whose inputs end before point 30
    np.testing.assert_array_equal(a.mu[:k + 1], b.mu[:k + 1])
    np.testing.assert_array_equal(a.Z[:k + 1, :15], b.Z[:k + 1, :15])
    # window k's mu is the mean of points 0 .. k + 14
    np.testing.assert_allclose(a.mu[3], pts[:18].mean(0))
    # the inverse of the targets gives the points back
    steps = np.arange(17, 39)
    back = a.invert(a.Z[steps - 15, 15:], steps)
    np.testing.assert_allclose(back[:, 0], pts[steps], atol=1e-6)
    f.save(tmp_path / "f.json")
    assert normalise.load(tmp_path / "f.json") == f


def test_history_floor_keeps_a_hover_finite():
    hover = np.tile([36.0, 120.0, 50.0], (30, 1))
    w = normalise.HistoryZScore(floor_m=5.0).windows(hover)
    assert np.isfinite(w.Z).all() and (w.sigma[:, 2] == 2.0).all()
    assert w.sigma[0, 0] == pytest.approx(5.0 / 111_132.0)


def test_train_frame_windows_equal_the_transformed_points():
    df = simulate.simulate(3, seed=1)
    s = normalise.ZScore.fit(df)
    pts = df[df.traj_id == "sim-000"][["lat", "lon", "alt"]].to_numpy()
    w = s.windows(pts)
    np.testing.assert_allclose(w.Z[5], s.transform(pts[5:22]), atol=1e-5)
    assert w.n_train_windows == len(pts) - 16 and len(w.Z) == len(pts) - 14
