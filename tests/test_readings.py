"""The reading ablations: frames, the loop-literal pretraining, parsing, and a tiny end-to-end run."""
import numpy as np
import pandas as pd
import pytest

from rlstm_utils.core.config import OnlineConfig, TrainConfig
from rlstm_utils.core.errors import ConfigError
from rlstm_utils.studies import paper, readings


def _tracks(n_traj=4, n=24, lat0=48.0, seed=0):
    rng = np.random.default_rng(seed)
    rows = []
    for j in range(n_traj):
        k = np.arange(n)
        lat = lat0 + j * 0.01 + k * 1e-4 + rng.normal(0, 1e-6, n)
        rows.append(pd.DataFrame(dict(traj_id=f"{lat0:.0f}-{j}", flight_id=f"{lat0:.0f}-{j}", t=k * 2.0,
                                      lat=lat, lon=2.0 + k * 1e-4, alt=100.0 + k)))
    return pd.concat(rows, ignore_index=True)


def test_whole_trajectory_frame_uses_the_future():
    x = np.c_[48 + np.arange(30) * 1e-3, np.full(30, 2.0), np.arange(30.0)]
    w = readings.WholeTrajectoryZScore().windows(x)
    assert np.allclose(w.mu[0], x.mean(0))              # the first window already knows the whole mean
    assert readings.BY_NAME["norm-whole"].uses_future and "uses the future" in readings.BY_NAME["norm-whole"].label


def test_region_frame_takes_its_region_statistics():
    train = pd.concat([_tracks(3, lat0=48.0), _tracks(2, lat0=44.0)])
    f = readings.RegionZScore.fit(train)
    assert f.counts == (3, 2)
    far = train[train.traj_id == "44-0"][["lat", "lon", "alt"]].to_numpy()
    assert f.region(far) == 1 and np.isclose(f.windows(far).mu[0, 0], f.scalers[1].mean[0])


def test_merged_draws_from_every_window():
    from rlstm_utils.data.normalise import ZScore

    df = _tracks(3)
    fr = ZScore.fit(df)
    arrays = [fr.windows(g[["lat", "lon", "alt"]].to_numpy()) for _, g in df.groupby("traj_id")]
    m = readings.merged(arrays)
    assert m.n_train_windows == sum(a.n_train_windows for a in arrays)


def test_parse():
    assert readings.parse("none") == ()
    assert [r.name for r in readings.parse("rlstm-reset")] == ["baseline", "rlstm-reset"]
    with pytest.raises(ConfigError):
        readings.parse("nonsense")


def test_run_tiny_end_to_end():
    train, test = _tracks(4), _tracks(2, n=22, seed=1).assign(traj_id=lambda d: "x" + d.traj_id)
    names = {"x48-0": "T1", "x48-1": "T2"}
    tcfg, ocfg = TrainConfig(epochs=1, iters_per_traj=3), OnlineConfig(iters=2)
    out = readings.run(train, test, names, tcfg, ocfg, repeats=2, readings=readings.READINGS,
                       rlstm={"baseline", "rlstm-reset"})
    s = readings.summary(out.results)
    assert set(s.reading) == {r.name for r in readings.READINGS}
    assert (readings.common_pairs(out.results).t >= 18).all()          # window-16 starts at t = 18
    assert set(s[s.reading == "rlstm-reset"].model) == {"rlstm"}
    assert "rlstm" in readings.wide(s).columns


def test_claims_verdicts():
    rows = []
    for model, err in (("rlstm", 5.0), ("rnn", 14.0), ("lstm", 20.0), ("cv", 3.0)):
        for r in range(2):
            for tn in ("T1", "T3", "T4"):
                rows += [dict(model=model, repeat=r, traj_id=tn, test_name=tn, t=t, step=1, j3d_geodesic_m=err)
                         for t in (17, 18, 19, 20)]
    c = paper.claims(pd.DataFrame(rows))
    assert set(c.verdict) <= set(paper.VERDICTS)
    assert (c.supported == (c.verdict == "supported")).all()
    assert c.set_index("claim").verdict.filter(like="T1, T3").iloc[0] == "not testable"
    assert c.claim.str.contains("8.71").any()
