"""The explore widgets' models, without a browser: each equals what evaluate, the online loop or follow
computes for the same state, and each view leaves a still that the report can draw."""
import numpy as np
import pytest
from conftest import make_traj

from rlstm_utils.core.config import OnlineConfig
from rlstm_utils.data import cleaning, simulate
from rlstm_utils.data.normalise import HistoryZScore
from rlstm_utils.data.windows import make_windows
from rlstm_utils.explore import display, explorer, globe, stepper
from rlstm_utils.learning import models, online
from rlstm_utils.predictors import MotionPredictor
from rlstm_utils.studies import evaluate


@pytest.fixture(scope="module")
def flights():
    return simulate.simulate(n_trajectories=2, seed=3)


def test_trajectory_model_shows_each_predictors_own_prediction_and_evaluates_error(flights):
    model = explorer.TrajectoryModel(flights, explorer.predictors_for(explorer.MOTION))
    tid = model.ids[1]
    model.select(tid)
    win = make_windows(flights[flights.traj_id == tid], 15, 2, partial=True)
    k = 7
    state = model.at(k)
    assert state["t"] == win.t[k]
    for name in explorer.MOTION:
        own = MotionPredictor.named(name).predict(win)[0]
        np.testing.assert_array_equal(state["pred_lla"][name], own[k])
        scored = evaluate.score(own, win, name, 0).groupby("t").j3d_geodesic_m.mean()
        np.testing.assert_allclose(model.errors(name).to_numpy(), scored.to_numpy())
    np.testing.assert_allclose(state["window"][-1], model.to_enu(win.X[k, -1]))
    assert np.abs(model.to_enu(model.points[0, :3])).max() < 1e-6           # ENU around the first report


def test_trajectory_view_moves_with_its_slider_and_leaves_a_still(flights):
    shown = explorer.view(explorer.TrajectoryModel(flights, explorer.predictors_for(("cv",))))
    bundle = shown._repr_mimebundle_()
    assert display.PLOT_CLASS in bundle["text/html"] and display.WIDGET_VIEW in bundle
    slider, live = shown.box.children[0].children[2], shown.box.children[2]
    before = np.array(live.data[2].x)                         # the window's east coordinates
    slider.value = 10
    assert not np.array_equal(np.array(live.data[2].x), before)
    np.testing.assert_allclose(live.data[2].x, shown.model.at(10)["window"][:, 0])


def test_trajectory_model_marks_the_reports_cleaning_dropped_where_they_were(flights):
    raw = flights.reset_index(drop=True)
    first = raw.traj_id.iloc[0]
    k = raw.index[raw.traj_id == first][30]
    raw.loc[k, "lat"] += 0.05                                    # a spike, 5.5 km off the track
    clean, clog = cleaning.clean(raw, cleaning.CleaningConfig(max_points=60))
    model = explorer.TrajectoryModel(clean, explorer.predictors_for(("cv",)), drops=clog.table)
    hit = [tid for tid in model.ids if len(model.select(tid).drops)]
    assert len(hit) == 1 and clean[clean.traj_id == hit[0]].flight_id.iloc[0] == raw.flight_id[k]
    drop = model.select(hit[0]).drops[model.drops.rule == "spike"]
    assert drop.t.tolist() == [raw.t[k]]
    np.testing.assert_allclose(model.drops_enu[model.drops.rule == "spike"][0],
                               model.to_enu(raw.loc[k, ["lat", "lon", "alt"]].to_numpy(float)))
    map_trace = [tr for tr in explorer.figure(model, 0).data if tr.name == "dropped by cleaning"][0]
    assert len(map_trace.x) == len(model.drops)


def test_online_model_rerun_equals_the_online_loop():
    df = make_traj(n=24, v_north=8.0)
    df["lon"] += np.linspace(0, 0.002, len(df))              # a little curvature
    pts = df[["lat", "lon", "alt"]].to_numpy()
    pre = models.build("lstm", 2, seeds=[4, 5])
    model = stepper.OnlineModel(pre, pts, seed=11, traj_key=2, cfg=OnlineConfig(iters=6))
    for cfg in (OnlineConfig(iters=4, lr=0.02, carry=False), OnlineConfig(iters=5, window=10)):
        model.rerun(cfg)
        start = pre.select([0])
        start.window = cfg.window
        ref = online.run(start, [HistoryZScore().windows(pts, cfg.window, cfg.horizon)], [11], cfg,
                         record_before=True, traj_keys=[2], progress=False)
        np.testing.assert_array_equal(model.after, ref.predictions[(0, 0)])
        np.testing.assert_array_equal(model.before, ref.before[(0, 0)])
        assert model.losses.shape == (len(model.steps), cfg.iters) and np.isfinite(model.losses).all()
        assert model.seconds > 0 and len(model.err_after) == len(model.steps)
    assert "rerun" in stepper._note(model)


def test_recorded_losses_are_the_losses_of_the_torch_path_and_change_nothing():
    pts = make_traj(n=20)[["lat", "lon", "alt"]].to_numpy()
    pre = models.build("lstm", 1, seeds=[1])
    wins = [HistoryZScore().windows(pts)]
    cfg = OnlineConfig(iters=3)
    torch_run = online.run(pre, wins, [0], cfg, progress=False, backend="torch", record_losses=True)
    plain = online.run(pre, wins, [0], cfg, progress=False, backend="torch")
    np.testing.assert_array_equal(torch_run.predictions[(0, 0)], plain.predictions[(0, 0)])
    assert plain.losses is None and torch_run.losses[(0, 0)].shape == (len(torch_run.steps), 3)
    native = online.run(pre, wins, [0], cfg, progress=False, record_losses=True)    # auto: native where it builds
    np.testing.assert_allclose(native.losses[(0, 0)], torch_run.losses[(0, 0)], rtol=1e-3, atol=1e-5)


def test_frames_local_frame_is_the_same_everywhere_and_the_paper_frame_is_not():
    enu, t = globe.turning_window()
    scaler = globe.default_scaler()
    seen = {name: globe.frames_at(enu, t, lat, lon, scaler) for name, (lat, lon) in globe.PLACES.items()}
    for f in seen.values():
        np.testing.assert_allclose(f["local"], enu, atol=1e-3)
    z_lon = {name: np.ptp(f["z"][:, 1]) for name, f in seen.items()}
    assert z_lon["antimeridian (Fiji)"] > 100 * z_lon["Paris"]      # split at +-180 deg
    assert z_lon["North Pole"] > 100 * z_lon["Paris"]               # longitudes fan out at the pole


def test_replay_model_raises_the_alerts_follow_writes(tmp_path):
    from rlstm_utils.encounters import scenario_study
    from rlstm_utils.explore import replayer

    model = replayer.ReplayModel(seed=7, predictor="cv", level=0.0, folder=tmp_path / "replay")
    run = scenario_study.follow(model.sbs_path, tmp_path / "follow", "cv", 0.0)
    key = lambda alerts: [(a["id"], a["state"], a["t"]) for a in alerts]   # noqa: E731
    assert model.alerts and key(model.alerts) == key(run.alerts)
    k = replayer.first_alert(model)
    state = model.at(k)
    assert state["open_pairs"] and all(p in set(model.table.pair) for p in state["open_pairs"])
    assert not model.at(0)["open_pairs"] or k == 0
    assert len(state["hex"]) == len(state["now"]) == len(state["radius"])


def test_alert_figure_puts_each_new_alert_at_the_pairs_midpoint_and_each_life_on_its_row():
    from datetime import timedelta

    import pandas as pd

    from rlstm_utils.encounters.scenario_study import Run
    from rlstm_utils.explore import figures
    from rlstm_utils.feeds import sbs
    from rlstm_utils.surveillance import tracks

    t = np.arange(0.0, 61.0, 2.0)
    df = pd.concat([pd.DataFrame(dict(traj_id=k, t=t, lat=47.0 + d * np.ones_like(t), lon=8.0 + 1e-5 * t, alt=100.0))
                    for k, d in (("a", 0.0), ("b", 0.002))], ignore_index=True)
    ha, hb = (sbs.hex_idents(["a", "b"])[k] for k in "ab")
    stamp = lambda s: (sbs.DEFAULT_BASE + timedelta(seconds=s)).isoformat()      # noqa: E731
    lives = ((10, "new"), (20, "update"), (30, "closed"))
    alerts = [dict(t=stamp(s), a=ha, b=hb, state=st, id="x1") for s, st in lives]
    truth = pd.DataFrame(dict(a_hex=[ha], b_hex=[hb], los=[True], t_cpa=[25.0], los_start=[22.0], los_end=[28.0]))
    grid = tracks.Grid(2000.0, (47.0, 8.0))
    fig = figures.alerts(df, [Run("cv", 0.9, alerts)], truth, grid)
    new = [tr for tr in fig.data if tr.name == "cv @ 0.9" and tr.mode == "markers"][0]
    xa, ya = grid.xy(47.0, 8.0 + 1e-4)
    xb, yb = grid.xy(47.002, 8.0 + 1e-4)                                       # both at t = 10 s
    np.testing.assert_allclose([new.x[0], new.y[0]], [(xa + xb) / 2e3, (ya + yb) / 2e3], rtol=1e-9)
    assert list(new.marker.symbol) == ["star"]                                  # within the true loss's span
    life = [tr for tr in fig.data if tr.name == "cv @ 0.9" and tr.mode == "lines+markers"][0]
    assert [x for x in life.x if x == x] == [10.0, 20.0, 30.0] and len(fig.layout.shapes) == 1
