"""The worked example in docs/architecture.md runs, and its predictor scores like any other."""
import re

import numpy as np
from conftest import make_traj

from rlstm_utils.core import paths
from rlstm_utils.predictors import MotionPredictor, Predictor, registry
from rlstm_utils.studies import evaluate


def test_architecture_example_adds_a_predictor():
    text = (paths.PROJECT_ROOT / "docs" / "architecture.md").read_text()
    code = re.search(r"## How to add a predictor.*?```python\n(.*?)```", text, re.S).group(1)
    scope: dict = {}
    exec(compile(code, "docs/architecture.md", "exec"), scope)
    try:
        _check_hold(scope["LastPosition"]())
    finally:
        registry.unregister("hold")


def _check_hold(hold):
    assert isinstance(hold, Predictor)
    assert registry.label("hold") == "Hold position" and "hold" in registry.names(kind="motion")
    df = make_traj(n=30)
    win = evaluate.make_windows(df, 15, 2)
    cv = MotionPredictor.named("cv").fit(win)
    res = evaluate.score_predictors([hold, cv], win)
    evaluate.check_same_pairs(res)
    means = res.groupby("model").j3d_geodesic_m.mean()
    assert means["hold"] > means["cv"]          # a moving track: staying put is worse
    assert np.isfinite(means).all()


def test_at_time_constant_velocity_is_exact_on_a_straight_track_with_irregular_intervals():
    rng = np.random.default_rng(0)
    df = make_traj(n=40)
    df["t"] = np.cumsum(rng.uniform(1.0, 6.0, len(df)))
    df["lat"] = 36.0 + 12.0 * df.t / 111_000.0            # 12 m/s north whatever the intervals
    win = evaluate.make_windows(df, 15, 2)
    cv = MotionPredictor.named("cv", m=4)
    at = evaluate.score(cv.predict(win, "at")[0], win, "cv", 0)
    nxt = evaluate.score(cv.predict(win, "next")[0], win, "cv", 0)
    assert at.j3d_geodesic_m.max() < 0.01                 # told the report times: exact (to 1 cm)
    assert nxt.j3d_geodesic_m.mean() > 1.0                # assuming the mean interval: not
