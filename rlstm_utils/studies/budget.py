"""Fewer iterations for the same accuracy: RLSTM's online step under several iteration budgets.

Every variant is an :class:`~rlstm_utils.core.config.OnlineConfig` (the paper's fixed ``k``, a smaller fixed
``k``, early stopping, the warm-start skip; see :func:`rlstm_utils.learning.online.run`), run on the same
(repeat, trajectory) copies with the same random streams, scored with :mod:`rlstm_utils.studies.evaluate` on the
same (trajectory, t) pairs as chapter 4. The capacity of a variant is

    UAVs followed in real time = throughput / (iterations per report) x interval,

throughput = model-iterations spent / wall seconds of the online steps (retrain + predict, all copies),
iterations per report = model-iterations spent / reports predicted (pooled over copies): the number of
reports the machine handles per second, times the seconds between two reports of one UAV.
"""
from __future__ import annotations

import time

import numpy as np
import pandas as pd

from ..core.config import OnlineConfig
from ..data.normalise import as_windows
from ..learning import models, online
from . import evaluate, metrics


def one_step_errors(pretrained: models.Ensemble, train_arrays, window: int = 15, horizon: int = 2):
    """The pretrained LSTM's one-step error over every training window whose next point exists and every
    pretrained copy: (Euclidean distance in normalised units, 3D error in metres), each flat."""
    wins = [as_windows(a, window, horizon) for a in train_arrays]
    n = [max(0, w.n_points - window) for w in wins]                            # windows whose next point exists
    Z = np.concatenate([w.Z[:k] for w, k in zip(wins, n)])
    mu = np.concatenate([w.mu[:k] for w, k in zip(wins, n)])
    sigma = np.concatenate([w.sigma[:k] for w, k in zip(wins, n)])
    pred = models.predict(pretrained, Z[:, :window])[:, :, 0]                  # (E, N, 3): step 1
    err = np.linalg.norm(pred - Z[None, :, window], axis=-1)
    to_geo = lambda z: z * sigma + mu                                          # noqa: E731
    err_m = metrics.point_errors(to_geo(pred), to_geo(Z[:, window])[None])["j3d_geodesic_m"]
    return err[np.isfinite(err)], err_m[np.isfinite(err_m)]


def skip_radius_from_training(pretrained: models.Ensemble, train_arrays, window: int = 15, horizon: int = 2,
                              quantile: float = 0.5, metres: bool = False):
    """A skip radius chosen on the *training* trajectories, never on the test ones: the ``quantile``
    (default the median) of the pretrained LSTM's one-step error (Euclidean, normalised units) over every
    training window and every pretrained copy. With it, RLSTM retrains at t only when the new point was
    predicted worse than the pretrained network typically predicts the training flights. ``metres``: also
    return the same quantile of the error in metres, ``(radius, metres)``, to say what the radius means."""
    err, err_m = one_step_errors(pretrained, train_arrays, window, horizon)
    radius = float(np.quantile(err, quantile))
    return (radius, float(np.quantile(err_m, quantile))) if metres else radius


def default_variants(base: OnlineConfig, skip_radii=(), radii_m=()) -> dict:
    """The compared settings, scaled from ``base.iters`` (the paper's k = 300 gives k = 300, 100, 30, early
    stopping with patience 25 and 50 at the default tolerance), then the skip at each of ``skip_radii``.
    Names are unique; a setting that coincides with an earlier one at a small k is left out. ``radii_m``
    (optional, one per radius): what each radius is in metres, for its name."""
    k = base.iters
    make = lambda **kw: OnlineConfig(**{**base.to_dict(), **kw})  # noqa: E731
    out = {f"k={k} (paper)" if k == 300 else f"k={k} (chapter 4)": base}
    for n in (round(k / 3), round(k / 10)):
        n = max(1, n)
        if f"k={n}" not in out and n != k:
            out[f"k={n}"] = make(iters=n)
    for p in (round(k / 12), round(k / 6)):
        p = max(1, p)
        out.setdefault(f"stop p={p}", make(stop_patience=p))
    radii = np.atleast_1d(skip_radii)
    metres = list(np.atleast_1d(radii_m)) if len(np.atleast_1d(radii_m)) else [None] * len(radii)
    for r, m in zip(radii, metres):
        name = f"skip ~{float(m):.0f} m (r={float(r):.3g})" if m is not None else f"skip r={float(r):.3g}"
        out.setdefault(name, make(skip_radius=float(r)))
    return out


def iterations_table(pretrained: models.Ensemble, trajectories, traj_ids, test: pd.DataFrame, frame, seeds,
                     variants: dict, traj_keys=None, repeats: int | None = None, dataset: str = "",
                     interval_s: float = 2.0, backend: str = "auto") -> pd.DataFrame:
    """Run RLSTM's online loop once per variant and tabulate accuracy against iterations spent.

    ``trajectories``: normalised arrays (``store.arrays``) of the trajectories ``traj_ids``; ``test``: their
    clean points (geodetic, for scoring); ``traj_keys``: their positions in chapter 4's list, so that copy
    (r, j) draws the same windows as there (then the paper's row reproduces chapter 4 on these
    trajectories); ``repeats``: the first that many pretrained copies (default all). One row per variant:
    mean and std across repeats of the two-step geodesic 3D error (chapter 4's T1..T7 'mean'), the mean
    model-iterations spent per report per copy, the wall seconds of the online steps, the throughput in
    model-iterations/s and the UAVs followed in real time at ``interval_s`` (module docstring).
    """
    R = pretrained.n_copies if repeats is None else min(repeats, pretrained.n_copies)
    model = pretrained.select(list(range(R)))
    window, horizon = next(iter(variants.values())).window, next(iter(variants.values())).horizon
    sub = test.set_index("traj_id").loc[list(traj_ids)].reset_index()
    win = evaluate.make_windows(sub, window, horizon, frame)
    rows = []
    for name, cfg in variants.items():
        tic = time.perf_counter()
        res = online.run(model, trajectories, seeds[:R], cfg, progress=False, backend=backend,
                         traj_keys=traj_keys)
        total = time.perf_counter() - tic
        preds = evaluate.online_predictions(res, list(traj_ids), win)
        scored = pd.concat([evaluate.score(p, win, name, r, dataset) for r, p in preds.items()], ignore_index=True)
        s = metrics.repeat_summary(scored).iloc[0]
        reports = sum(len(p) for p in res.predictions.values())
        spent = int(res.iterations.sum())
        secs = float(res.step_seconds.sum())
        per_report = spent / reports
        throughput = spent / secs if secs > 0 else np.nan
        rows.append(dict(variant=name, iters=cfg.iters, stop_patience=cfg.stop_patience, stop_tol=cfg.stop_tol,
                         skip_radius=cfg.skip_radius, repeats=int(s.repeats), mean_m=float(s["mean"]),
                         std_m=float(s["std"]), iters_per_report=per_report,
                         min_iters_per_report=float(min(res.iterations[i] / len(res.predictions[c])
                                                        for i, c in enumerate(res.copies))),
                         max_iters_per_report=float(max(res.iterations[i] / len(res.predictions[c])
                                                        for i, c in enumerate(res.copies))),
                         online_s=secs, run_s=total, iters_per_s=throughput,
                         reports_per_s=reports / secs if secs > 0 else np.nan,
                         uavs_realtime=reports / secs * interval_s if secs > 0 else np.nan))
    return pd.DataFrame(rows)
