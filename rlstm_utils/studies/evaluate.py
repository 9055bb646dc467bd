"""The evaluation protocol: every predictor, the same (trajectory, t) pairs.

On every test trajectory, at every t from ``window + horizon`` (17) on with
t+1 .. t+horizon known, each predictor predicts t+1 and t+2 from points up
to t (networks and motion models see the last ``window`` of them; RLSTM has
also trained on all of them). :func:`score` turns predictions into the tidy
results table, one row per (dataset, model, repeat, traj_id, t, step).
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from ..core.errors import RLSTMError
from ..data.normalise import COORDS
from ..data.windows import Windows, make_windows, train_windows  # noqa: F401  (the chapters call evaluate.*)
from ..learning import models
from ..predictors import FrozenNetwork, MotionPredictor
from . import metrics


def network_predictions(model: models.Ensemble, win: Windows) -> np.ndarray:
    """Geodetic predictions (E, N, horizon, 3) of every copy of a frozen model."""
    return FrozenNetwork(model).predict(win)


def score(pred: np.ndarray, win: Windows, model: str, repeat: int, dataset: str = "") -> pd.DataFrame:
    """Tidy results of one predictor and repeat: ``pred`` (N, horizon, 3) geodetic.

    Targets that do not exist (NaN in ``win.Y``: the last steps of partial windows) are not rows."""
    N, H = pred.shape[:2]
    err = metrics.point_errors(pred, win.Y)
    out = pd.DataFrame({
        "dataset": dataset, "model": model, "repeat": repeat,
        "traj_id": np.repeat(win.traj_id, H), "t": np.repeat(win.t, H),
        "step": np.tile(np.arange(1, H + 1), N),
        **{f"{c}_hat": pred[..., k].ravel() for k, c in enumerate(COORDS)},
        **{c: win.Y[..., k].ravel() for k, c in enumerate(COORDS)},
        **{k: v.ravel() for k, v in err.items()},
    })
    known = np.isfinite(np.asarray(win.Y, float)).all(-1).ravel()
    return out if known.all() else out[known].reset_index(drop=True)


def online_predictions(result, trajectories_ids, win: Windows):
    """Map :class:`rlstm_utils.learning.online.OnlineResult` onto the evaluation windows.

    ``win`` must come from the same frame as the online run's windows.
    Returns {repeat: (N, horizon, 3) geodetic} aligned with ``win``.
    """
    index = {(tid, t): i for i, (tid, t) in enumerate(zip(win.traj_id, win.t))}
    out = {}
    for (r, j), p in result.predictions.items():
        tid = trajectories_ids[j]
        rows = [index[(tid, int(t))] for t in result.steps[:len(p)]]
        out.setdefault(r, np.full((len(win), p.shape[1], 3), np.nan))[rows] = (
            p * win.sigma[rows][:, None] + win.mu[rows][:, None])
    return out


def check_same_pairs(results: pd.DataFrame) -> None:
    """Raise unless every (model, repeat) was scored on the same (traj_id, t, step) set."""
    keys = results.groupby(["model", "repeat"])[["traj_id", "t", "step"]].apply(
        lambda g: hash(tuple(sorted(map(tuple, g.to_numpy())))))
    if keys.nunique() > 1:
        raise RLSTMError(f"predictors were scored on different pairs: {keys.to_dict()}")


def score_predictors(predictors, win: Windows, dataset: str = "", names: dict | None = None,
                     formulation: str = "next") -> pd.DataFrame:
    """Score every :class:`~rlstm_utils.predictors.Predictor` on ``win``, every repeat of each.

    ``names``: {traj_id: "T1", ...} marks the paper's test trajectories.
    """
    parts = []
    for p in predictors:
        pred = p.predict(win, formulation)
        parts += [score(pred[r], win, p.name, r, dataset) for r in range(len(pred))]
    return add_test_names(pd.concat(parts, ignore_index=True), names)


def frozen_results(networks: dict, physics: dict, win: Windows, dataset: str = "",
                   names: dict | None = None) -> pd.DataFrame:
    """Score frozen networks (every copy is a repeat) and motion models on ``win``.

    ``networks``: {arch: Ensemble}; ``physics``: {name: fitted MotionModel}.
    """
    predictors = ([FrozenNetwork(m, arch) for arch, m in networks.items()]
                  + [MotionPredictor(mm) for mm in physics.values()])
    return score_predictors(predictors, win, dataset, names)


def trajectory_summary(results: pd.DataFrame) -> pd.DataFrame:
    """One row per (model, repeat, trajectory): predictions, invalid ones (non-finite or off the
    globe, left out of the means), mean 3D error and per-axis MAE (m) of the valid ones."""
    keys = [k for k in ("model", "repeat", "traj_id", "test_name") if k in results]
    return (results.assign(_invalid=~metrics.valid(results)).groupby(keys)
            .agg(predictions=("j3d_geodesic_m", "size"), invalid=("_invalid", "sum"),
                 j3d_geodesic_m=("j3d_geodesic_m", "mean"),
                 mae_north_m=("north_m", lambda v: v.abs().mean()), mae_east_m=("east_m", lambda v: v.abs().mean()),
                 mae_up_m=("jz_m", lambda v: v.abs().mean())).reset_index())


def add_test_names(results: pd.DataFrame, names: dict | None) -> pd.DataFrame:
    """Column ``test_name``: T1..T7 for the paper's test trajectories, "" otherwise."""
    names = names or {}
    return results.assign(test_name=results.traj_id.map(names).fillna(""))
