"""Chapter 7 (the surveillance system): the notebook headless, Fig. 2's diagram, the learned-predictor adapter."""

import numpy as np
import pandas as pd

from rlstm_utils.encounters import scenario, scenario_study
from rlstm_utils.learning import models
from rlstm_utils.predictors import baselines
from rlstm_utils.predictors.residual import LocalFrame, ResidualPredictor
from rlstm_utils.report import diagrams
from rlstm_utils.surveillance import conflicts, predict
from rlstm_utils.surveillance.service import Service, ServiceConfig


def test_fig2_structure_draws_the_loop_with_the_given_settings():
    import matplotlib.pyplot as plt

    fig = diagrams.fig2_structure(window=15, horizon=2, iters=300)
    text = " ".join(t.get_text() for t in fig.axes[0].texts)
    assert "pretraining on T" in text and "k = 300" in text and "from t = 17" in text and "p(t+2)" in text
    assert "t-14 .. t" in text
    small = diagrams.fig2_structure(window=16, horizon=3, iters=5)
    assert "from t = 19" in " ".join(t.get_text() for t in small.axes[0].texts)
    plt.close("all")


def _residual(n_copies=2, seed=0):
    model = models.build("lstm", n_copies=n_copies, seeds=list(range(seed, seed + n_copies)), window=15, horizon=2)
    frame = LocalFrame(baselines.PHYSICS["cv"](horizon=2), "at", (30.0, 30.0, 3.0), (5.0, 5.0, 1.0))
    return ResidualPredictor("residual_cv", model, frame)


def test_learned_adapter_means_the_repeats_and_plugs_into_the_service(traj):
    res = _residual()
    adapter = predict.LearnedAdapter(res)
    assert adapter.kind == "learned" and adapter.name == "residual_cv" and adapter.window == 15
    assert isinstance(adapter, predict.Predictor)
    df = traj(n=20)
    X, T = df[["lat", "lon", "alt"]].to_numpy()[None, :15], df.t.to_numpy()[None, :15]
    tau = predict.horizons(T)
    full = res.predict_at(X, T, tau)
    assert full.shape == (2, 1, 5, 3)
    np.testing.assert_allclose(adapter.predict_at(X, T, tau), full.mean(0))
    np.testing.assert_allclose(predict.LearnedAdapter(res, repeat=1).predict_at(X, T, tau), full[1])
    # the service routes long tracks to it; the rest to the motion model
    df, truth = scenario.encounters(seed=1, n_pairs=1, n_distractors=0)
    from rlstm_utils.feeds import feed, sbs

    lines = list(sbs.to_sbs(df))
    service = Service(ServiceConfig(status_every_s=0), learned=adapter,
                      radius={"cv": conflicts.Radius.zero(), adapter.name: conflicts.Radius.zero()})
    summary = service.run(feed.paced(sbs.parse(lines), None))
    assert summary["predicted_by"].get("residual_cv", 0) > 0 and summary["predicted_by"].get("cv", 0) > 0
    totals, _ = scenario.score(service.alerts.written, truth)
    assert totals["recall"] == 1.0


def test_a_learned_predictor_is_calibrated_on_full_windows_only(traj):
    seen = []

    class Spy:
        name, kind, window = "spy", "learned", 15

        def predict_at(self, X, T, tau_f):
            seen.append(X.shape[1])
            return predict.motion("cv").predict_at(X, T, tau_f)

    df = pd.concat([traj(n=40, traj_id="a"), traj(n=25, traj_id="b", lon0=120.01)])
    df = df.assign(lat_true=df.lat, lon_true=df.lon, alt_true=df.alt)
    radius = conflicts.calibrate(Spy(), df, level=0.5)
    assert set(seen) == {15} and radius.predictor == "spy"
    seen.clear()
    conflicts.calibrate(predict.motion("cv"), df, level=0.5)      # motion models: every window from 2 points


def test_study_scores_and_aggregate(tmp_path):
    df, truth = scenario.encounters(seed=3, n_pairs=2, n_distractors=2)
    from rlstm_utils.feeds import sbs

    path = tmp_path / "enc.sbs"
    sbs.write_sbs(df, path)
    run = scenario_study.follow(path, tmp_path / "out", "cv", 0.0)
    table = scenario_study.score_table([run], truth, seed=3)
    assert table.loc[0, "recall"] == 1.0 and table.loc[0, "radius_30s_m"] == 0.0
    agg = scenario_study.aggregate(pd.concat([table, table.assign(seed=4)]))
    assert agg.loc[0, "losses"] == 2 * table.loc[0, "losses"] and agg.loc[0, "scenarios"] == 2
    frame = scenario_study.alerts_frame(run.alerts, truth)
    assert frame.true[frame.state == "new"].sum() == table.loc[0, "alert_encounters"] - table.loc[0, "false_alerts"]
    assert "**cv** at level 0" in scenario_study.findings(agg)


def test_the_findings_name_a_detector_that_meets_the_warning_goal_or_say_none_does():
    row = dict(level=0.0, losses=4, alerted=4, recall=1.0, warning_s_min=6.0, warning_s_median=20.0, alert_encounters=5)
    scores = pd.DataFrame([dict(row, detector="mix", alerted_by_warning=3, false_alerts=1),
                           dict(row, detector="kf", alerted_by_warning=4, false_alerts=2)])
    assert "with the fewest false alerts: **kf** at level 0, 2." in scenario_study.findings(scores)
    late = scores.assign(alerted_by_warning=[3, 2])
    assert "No detector alerts every loss at least 15 s ahead. The most in time: **mix** at level 0, 3 of 4" \
        in scenario_study.findings(late)


# The chapter itself runs headless in the quick report (tests/test_report.py), like every chapter.
