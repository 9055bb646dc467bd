"""Prediction error and the coverage of the probe's spreads, per look-ahead and per flight pattern.

For every window the service would show a predictor (:func:`rlstm_utils.surveillance.predict.window_errors`) on flights
with known true positions, the error at each look-ahead ``tau``; with a calibrated
:class:`rlstm_utils.surveillance.uncertainty.Spread`, whether the true position lies inside the track's own region at
the
spread's level -- horizontally (the error within the factor times the track's scale) and
vertically apart. A spread that covers 90 % overall by over-covering straight flight and
under-covering turns shows here as cells far from 90 %. Cells with fewer than ``MIN_POINTS``
windows are reported with their count but no coverage.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from ..surveillance.predict import WINDOW
from ..surveillance.uncertainty import Spread, scores_at, shown_windows

MIN_POINTS = 500
LAGS = (10.0, 20.0, 30.0, 45.0, 60.0, 90.0, 120.0)


def by_pattern(predictor, df: pd.DataFrame, lags=LAGS, spread: Spread | None = None, by: str = "mission",
               min_points: int = MIN_POINTS, from_report: int | None = None) -> pd.DataFrame:
    """One row per value of ``df[by]`` (and ``"all"``) and look-ahead: ``n``, mean 3D error, median and p90
    horizontal error, mean vertical error, and (with ``spread``) ``coverage_h``, ``coverage_v``. Every window the
    service would show the predictor (:func:`rlstm_utils.surveillance.predict.shown_windows`), or with ``from_report``
    only those ending
    at a flight's ``from_report``-th report or later: predictors shown different windows (the look-ahead network
    takes tracks from their 15th report) are then scored on the same (flight, time) pairs."""
    lags = np.asarray(lags, float)
    rows = []
    parts = {str(k): g for k, g in df.groupby(by, sort=True)}
    kw = shown_windows(predictor)                             # as the service shows it and its spread was calibrated
    if from_report is not None:
        kw = {"window": kw.get("window", WINDOW), "min_points": max(kw.get("min_points", 2), from_report)}
    scored = {k: scores_at(predictor, g, lags, **kw) for k, g in parts.items()}
    scored["all"] = tuple(np.concatenate(p) for p in zip(*scored.values()))
    for key, (eh, ev, sh, sv) in scored.items():
        for j, lag in enumerate(lags):
            ok = np.isfinite(eh[:, j]) & np.isfinite(ev[:, j])
            h, v = eh[ok, j], ev[ok, j]
            row = {by: key, "lag_s": float(lag), "n": int(ok.sum()), "predictor": predictor.name,
                   "mean_3d_m": float(np.mean(np.hypot(h, v))) if ok.any() else np.nan,
                   "median_h_m": float(np.median(h)) if ok.any() else np.nan,
                   "p90_h_m": float(np.percentile(h, 90)) if ok.any() else np.nan,
                   "mean_v_m": float(np.mean(v)) if ok.any() else np.nan}
            if spread is not None:
                ch, cv = spread.factor(lag)
                enough = ok.sum() >= min_points
                row["coverage_h"] = float(np.mean(h <= ch * sh[ok, j])) if enough else np.nan
                row["coverage_v"] = float(np.mean(v <= cv * sv[ok, j])) if enough else np.nan
                row["level"] = spread.level
            rows.append(row)
    return pd.DataFrame(rows)


__all__ = ["LAGS", "MIN_POINTS", "by_pattern"]
