"""The widgets refuse a bad argument in one line naming it and what it may be (the command line's messages):
never a KeyError, a SystemExit in a notebook, or a picture that disagrees with its slider."""
import numpy as np
import pandas as pd
import pytest
from conftest import make_traj

from rlstm_utils import explore
from rlstm_utils.core.errors import ConfigError

DF = pd.concat([make_traj(40, "a"), make_traj(40, "b", v_north=-6.0)], ignore_index=True)


@pytest.mark.parametrize("call, message", [
    (lambda: explore.trajectory(pd.DataFrame()), "data needs the columns traj_id, flight_id, t, lat, lon, alt"),
    (lambda: explore.trajectory(DF.iloc[:0]), "data has no rows"),
    (lambda: explore.trajectory(DF, window=0), "window must be an integer >= 2 and <= 128, not 0"),
    (lambda: explore.trajectory(DF, step=-5), "step must be an integer >= 0, not -5"),
    (lambda: explore.trajectory(DF, step=10**9), "step must be an integer from 0 to"),
    (lambda: explore.trajectory(DF, predictors=[]), "predictors is empty"),
    (lambda: explore.trajectory(DF, formulation="later"), "formulation must be one of at, next, not 'later'"),
    (lambda: explore.replay(predictor="lstm"), "predictor must be one of ca, cv, imm, kf, not 'lstm'"),
    (lambda: explore.replay(seed=-1), "seed must be an integer >= 0"),
    (lambda: explore.replay(seed="abc"), "seed must be an integer >= 0"),
    (lambda: explore.replay(level=1.5), "level must be a number >= 0 and < 1"),
    (lambda: explore.replay(step=-1), "step must be an integer >= 0, not -1"),
    (lambda: explore.frames(scaler="bogus"), "scaler must be a ZScore"),
    (lambda: explore.frames(window=(np.zeros((5, 3)), np.arange(3.0))),
     "window must be (positions (n, 3), times (n,))"),
    (lambda: explore.frames(window=(np.zeros((0, 3)), np.zeros(0))), "with n >= 2"),
    (lambda: explore.online(None, None), "pretrained must be the pretrained network"),
])
def test_a_bad_widget_argument_is_one_line_naming_it(call, message):
    with pytest.raises(ConfigError) as got:
        call()
    assert message in str(got.value) and "\n" not in str(got.value)


def test_one_predictor_name_alone_is_a_list_of_one():
    shown = explore.trajectory(DF, predictors="kf")
    assert [p.name for p in shown.model.predictors] == ["kf"]
