"""The online mixture: causal weights, the experts' own answer when alone, safe at the antimeridian."""
import dataclasses

import numpy as np
import pytest

from rlstm_utils.core.errors import ConfigError
from rlstm_utils.data import geo, heldout
from rlstm_utils.predictors import MotionPredictor
from rlstm_utils.predictors.mixture import OnlineMixture
from rlstm_utils.studies import evaluate


class Fixed:
    """A test expert: returns the predictions it was given."""

    def __init__(self, name, pred):
        self.name, self.pred = name, pred

    def predict(self, win, formulation="next"):
        return self.pred


@pytest.fixture(scope="module")
def win():
    geom = heldout.geometry_cases(seed=0)
    return evaluate.make_windows(geom[geom.case.isin(["straight_antimeridian", "turn_antimeridian"])], 15, 2)


def shifted(win, east_m):
    """The targets moved ``east_m`` metres east: an expert that is always that far off."""
    ref = win.Y[..., :]
    e, n, u = geo.geodetic_to_enu(ref[..., 0], ref[..., 1], ref[..., 2], ref[..., 0], ref[..., 1], ref[..., 2])
    lat, lon, alt = geo.enu_to_geodetic(e + east_m, n, u, ref[..., 0], ref[..., 1], ref[..., 2])
    return np.stack([lat, lon, alt], -1)[None]


def errors(pred, win):
    return evaluate.score(pred[0], win, "m", 0).j3d_geodesic_m.to_numpy()


def test_one_expert_is_that_expert(win):
    cv = MotionPredictor.named("cv")
    alone = cv.predict(win)
    mixed = OnlineMixture("mix", [cv]).predict(win)
    assert np.allclose(errors(mixed, win), errors(alone, win), atol=1e-6)


def test_follows_the_better_expert_and_stays_on_the_globe(win):
    good, bad = Fixed("good", shifted(win, 1.0)), Fixed("bad", shifted(win, 200.0))
    mix = OnlineMixture("mix", [bad, good], forget=0.9, pseudo=1.0, power=2.0)
    err = errors(mix.predict(win), win)
    assert np.isfinite(err).all() and err.max() < 200.0          # no average of 179.99 and -179.99 deg
    late = win.t >= win.t.min() + 10                               # after a few scored reports
    assert np.median(err.reshape(-1, 2)[late]) < 3.0
    assert np.allclose(mix.weights.sum(0), 1.0)


def test_weights_use_only_reports_already_received(win):
    mix = OnlineMixture("mix", [Fixed("a", shifted(win, 5.0)), Fixed("b", shifted(win, 50.0))])
    before = mix.predict(win)
    rows = np.flatnonzero(win.traj_id == win.traj_id[0])
    m = rows[20]                                                   # change what row m's targets turn out to be
    Y = win.Y.copy()
    Y[m] += [0.001, 0.001, 30.0]
    after = OnlineMixture("mix", mix.experts).predict(dataclasses.replace(win, Y=Y))
    known_before = rows[win.t[rows] <= win.t[m]]                   # rows that cannot have seen those reports
    assert np.array_equal(before[:, known_before], after[:, known_before])
    assert np.abs(before[:, rows[25]] - after[:, rows[25]]).max() > 1e-7   # later rows do


def test_an_expert_without_a_prediction_gets_no_weight(win):
    broken = shifted(win, 5.0)
    broken[:, ::3] = np.nan
    mix = OnlineMixture("mix", [Fixed("broken", broken), Fixed("ok", shifted(win, 20.0))])
    pred = mix.predict(win)
    assert np.isfinite(pred).all()
    assert (mix.weights[0, :, ::3] == 0).all()


def test_settings_are_checked():
    with pytest.raises(ConfigError, match="forget"):
        OnlineMixture("mix", [], forget=1.5)
