"""Chapter 6's learned predictor: the local frame is the same anywhere, zero output weights are the prior,
the plausibility gate falls back to it, and a saved predictor reloads to the same predictions."""
import json

import numpy as np
import pandas as pd
import pytest
import torch

from rlstm_utils.core.config import BeyondConfig
from rlstm_utils.data import geo
from rlstm_utils.learning import models
from rlstm_utils.predictors import MotionPredictor, baselines
from rlstm_utils.predictors.residual import LocalFrame, ResidualPredictor, rotate
from rlstm_utils.studies import beyond, default_model, evaluate


def _track(lat0, lon0, heading_deg=30.0, n=40, seed=0, turn_deg_s=0.0):
    """One trajectory flown the same way (speed, turn, jittered 2-3 s reports) from (lat0, lon0)."""
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(2.0, 3.0, n - 1))])
    heading = np.radians(heading_deg + turn_deg_s * t)
    v = 25.0
    e = np.concatenate([[0.0], np.cumsum(v * np.sin(heading[:-1]) * np.diff(t))])
    nn = np.concatenate([[0.0], np.cumsum(v * np.cos(heading[:-1]) * np.diff(t))])
    lat, lon, alt = geo.enu_to_geodetic(e, nn, 0.5 * t, lat0, lon0, 100.0)
    lon = (np.asarray(lon) + 180.0) % 360.0 - 180.0
    return pd.DataFrame(dict(traj_id="a", flight_id="a", t=t, lat=lat, lon=lon, alt=alt))


def _frame(prior="cv"):
    return LocalFrame(baselines.PHYSICS[prior](horizon=2), "next", (300.0, 300.0, 20.0), (10.0, 10.0, 2.0), 4)


@pytest.mark.parametrize("where", [(48.85, 179.995), (89.99, 10.0), (-89.99, -120.0), (0.0, -179.999)])
def test_the_same_motion_gives_the_same_inputs_anywhere(where):
    frame = _frame()
    ref = frame.encode(evaluate.make_windows(_track(48.85, 2.35, turn_deg_s=1.0), 15, 2))
    there = frame.encode(evaluate.make_windows(_track(*where, turn_deg_s=1.0), 15, 2))
    np.testing.assert_allclose(there[0], ref[0], atol=1e-4)      # network inputs (normalised units)
    # the prior's extrapolation in the track frame (ENU axes turn with the meridians; the track frame does not)
    np.testing.assert_allclose(rotate(there[1], -there[2][1]), rotate(ref[1], -ref[2][1]), atol=1e-3)


def test_windows_round_trip_to_the_targets():
    frame = _frame()
    df = _track(36.0, 120.0, turn_deg_s=2.0)
    win = evaluate.make_windows(df, 15, 2)
    tw = frame.windows(df[["lat", "lon", "alt", "t"]].to_numpy(), 15, 2)
    z, prior, refs = frame.encode(win)
    target = tw.Z[win.t - 15, 15:]                                # the residual targets of those windows
    back = frame.decode(target[None], prior, refs)[0]
    np.testing.assert_allclose(back, win.Y, atol=1e-6)            # prior + residual = the real reports


def test_zero_output_weights_are_the_prior_exactly():
    df = _track(47.0, 8.0, turn_deg_s=1.5)
    win = evaluate.make_windows(df, 15, 2)
    cv = MotionPredictor.named("cv", m=4)
    frame = LocalFrame(cv.model, "next", (300.0, 300.0, 20.0), (10.0, 10.0, 2.0), 4)
    net = beyond.zero_head(models.build("lstm", 2, seeds=[0, 1], n_features=4))
    p = ResidualPredictor("res-lstm", net, frame)
    np.testing.assert_allclose(p.predict(win), np.repeat(cv.predict(win), 2, axis=0), atol=1e-9)
    assert p.fallbacks.sum() == 0


def test_an_implausible_correction_falls_back_to_the_prior():
    df = _track(47.0, 8.0)
    win = evaluate.make_windows(df, 15, 2)
    cv = MotionPredictor.named("cv", m=4)
    net = beyond.zero_head(models.build("lstm", 1, seeds=[0], n_features=4))
    with torch.no_grad():
        net.p("fc_b").fill_(1e3)                                  # a correction of kilometres
    p = ResidualPredictor("res-lstm", net, LocalFrame(cv.model, "next", (300.0,) * 2 + (20.0,),
                                                      (10.0,) * 2 + (2.0,), 4))
    np.testing.assert_allclose(p.predict(win), cv.predict(win), atol=1e-9)
    assert p.fallbacks.sum() == len(win)


def test_a_saved_predictor_reloads_to_the_same_predictions(tmp_path):
    df = pd.concat([_track(47.0, 8.0, seed=s, turn_deg_s=s * 0.5).assign(traj_id=f"t{s}", flight_id=f"f{s}")
                    for s in range(6)], ignore_index=True)
    cfg = BeyondConfig(motion=("cv",), priors=("cv",), epochs=1, iters_per_traj=5, repeats=2)
    p = beyond.build(df, dict(prior="cv", online_iters=0, formulation="next"), cfg)
    default_model.save(p, tmp_path, cfg, {}, [])
    q = default_model.load(tmp_path)
    win = evaluate.make_windows(df, 15, 2)
    np.testing.assert_array_equal(p.predict(win), q.predict(win))


@pytest.mark.parametrize("formulation", ["next", "at"])
def test_the_shipped_default_model_is_made_by_this_code(formulation):
    made = json.loads((default_model.shipped_dir(formulation) / "made.json").read_text())
    assert made["folder"] == default_model.default_dir(formulation).name, (
        "the default model's training code or settings changed: ship it again with "
        "`python -m rlstm_utils.studies.beyond` (about a minute on 2 cores)")
    assert not made["dirty"] and default_model.default_location(formulation) == default_model.shipped_dir(formulation)


def test_a_shipped_model_made_by_other_code_is_not_used(tmp_path, monkeypatch):
    """Its folder name differs from the cache key of this code: the user's cache is used (here filled with the
    same files, so nothing trains)."""
    import shutil

    monkeypatch.setenv("RLSTM_CACHE", str(tmp_path / "cache"))
    stale = tmp_path / "weights" / "mix-next"
    shutil.copytree(default_model.shipped_dir("next"), stale)
    (stale / "made.json").write_text(json.dumps({"folder": "beyond-0.0.0-next-000000000000"}))
    monkeypatch.setattr(default_model, "SHIPPED", tmp_path / "weights")
    cache = default_model.default_dir("next")
    assert default_model.default_location("next") == cache
    shutil.copytree(stale, cache)
    p = default_model.load_default("next")
    assert p.folder == cache and p.choice == default_model.load(default_model.shipped_dir("next")).choice
