r"""The paper's error measures (eqs. 1-12) and the ones a reader can trust.

Per predicted point (eqs. 1-3), in the paper's units:

.. math:: Jx_t = \hat{Lat}_t - Lat_t, \quad Jy_t = \hat{Lon}_t - Lon_t, \quad
          Jz_t = \hat{Alt}_t - Alt_t

and three variants of the 3D error of eq. (4):

* ``printed`` -- eq. (4) as printed, *dividing* the degree errors by 114,100
  and 89,900: the horizontal terms become ~1e-10 m and J3d reduces to |Jz|;
* ``paper`` -- the intended metres: Jx x 114,100 m/deg, Jy x 89,900 m/deg;
* ``geodesic`` -- the length of the error vector in the WGS84 East-North-Up
  frame at the true point. **The headline metric.**

Eqs. (9)-(11) are called MSE in the paper but average *signed* errors; we
report them as ``bias`` and add the mean absolute error and the RMSE, all in
metres along north (x), east (y) and up (z).
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from ..data import geo

LAT_M, LON_M = 114_100.0, 89_900.0   # the paper's metres per degree


def point_errors(pred, true) -> dict:
    """Errors of predictions ``pred`` against ``true``, both (..., 3) lat/lon/alt.

    A prediction that is not a point on the globe -- a non-finite coordinate, or
    |lat| > 90, which a network extrapolating far outside its training range can
    output -- is **invalid**: ``on_globe`` is False and every error column is NaN,
    so that the summaries below count it (``invalid``) and leave it out of every
    mean instead of averaging in a placeholder. Longitudes are wrapped to
    [-180, 180) before the errors are computed.
    """
    pred, true = np.array(pred, float), np.asarray(true, float)
    on_globe = (np.abs(pred[..., 0]) <= 90) & np.isfinite(pred).all(-1)
    pred[~on_globe] = np.nan                     # invalid: NaN errors, never a placeholder
    pred[..., 1] = (pred[..., 1] + 180.0) % 360.0 - 180.0
    jx, jy, jz = (pred - true)[..., 0], (pred - true)[..., 1], (pred - true)[..., 2]
    with np.errstate(invalid="ignore", over="ignore"):
        e, n, u = geo.geodetic_to_enu(pred[..., 0], pred[..., 1], pred[..., 2],
                                      true[..., 0], true[..., 1], true[..., 2])
        out = dict(
            jx_deg=jx, jy_deg=jy, jz_m=jz,
            north_m=n, east_m=e, up_m=u,
            j3d_printed=np.sqrt((jx / LAT_M) ** 2 + (jy / LON_M) ** 2 + jz ** 2),
            j3d_paper_m=np.sqrt((jx * LAT_M) ** 2 + (jy * LON_M) ** 2 + jz ** 2),
            j3d_geodesic_m=np.sqrt(e ** 2 + n ** 2 + u ** 2),
        )
    overflow = on_globe & ~np.isfinite(out["j3d_geodesic_m"]) & np.isfinite(true).all(-1)
    if overflow.any():                           # e.g. an altitude of 1e300 m: no finite error either
        on_globe = on_globe & ~overflow
        for v in out.values():
            v[overflow] = np.nan
    out["on_globe"] = on_globe
    return out


def valid(results: pd.DataFrame, column: str = "j3d_geodesic_m") -> np.ndarray:
    """Which rows of a results table hold a valid prediction (finite error, on the globe)."""
    ok = np.isfinite(results[column].to_numpy(float))
    if "on_globe" in results:
        ok &= results.on_globe.to_numpy(bool)
    return ok


J3D = {"printed": "j3d_printed", "paper": "j3d_paper_m", "geodesic": "j3d_geodesic_m"}
# x and y are the East-North-Up components at the true point; z is the altitude difference
# itself (Jz): for a miss of many kilometres the ENU "up" would be mostly Earth curvature
AXES = {"x (north)": "north_m", "y (east)": "east_m", "z (up)": "jz_m"}


def two_step_mean(results: pd.DataFrame, column: str = "j3d_geodesic_m") -> pd.DataFrame:
    r"""Eq. (8): :math:`\bar{J3d}_t = (J3d_{t+1} + J3d_{t+2}) / 2` for every prediction step.

    Invalid predictions (NaN errors) are left out of the mean; ``invalid`` counts them per step
    (a step with no valid prediction has a NaN mean)."""
    keys = [c for c in ("dataset", "model", "repeat", "traj_id", "t") if c in results]
    g = results.assign(invalid=~valid(results, column)).groupby(keys, sort=False)
    return g.agg(**{column: (column, "mean"), "invalid": ("invalid", "sum")}).reset_index()


def axis_summary(results: pd.DataFrame, by=("model",)) -> pd.DataFrame:
    """Per-axis MAE, RMSE and bias (signed mean, the paper's eqs. 9-11), metres.

    x north and y east (ENU at the true point), z the altitude difference;
    also the 3D RMSE and median, over the valid predictions only, and how many
    predictions were invalid (non-finite or off the globe; ``invalid``, also
    as ``off_globe`` for older callers).
    """
    rows = []
    ok_all = valid(results)
    for key, g in results.assign(_ok=ok_all).groupby(list(by), sort=False):
        row = dict(zip(by, key if isinstance(key, tuple) else (key,)))
        ok = g["_ok"].to_numpy(bool)
        g = g[ok]
        for name, col in zip(("north", "east", "up"), AXES.values()):
            v = g[col].to_numpy()
            row[f"mae_{name}"] = np.abs(v).mean() if len(v) else np.nan
            row[f"rmse_{name}"] = np.sqrt((v ** 2).mean()) if len(v) else np.nan
            row[f"bias_{name}"] = v.mean() if len(v) else np.nan
        j = g.j3d_geodesic_m.to_numpy()
        row["rmse_3d"] = np.sqrt((j ** 2).mean()) if len(j) else np.nan
        row["median_3d"] = float(np.median(j)) if len(j) else np.nan
        row["invalid"] = int((~ok).sum())
        row["off_globe"] = row["invalid"]
        rows.append(row)
    return pd.DataFrame(rows)


def repeat_summary(results: pd.DataFrame, column: str = "j3d_geodesic_m", by=("model",),
                   confidence: float = 0.95) -> pd.DataFrame:
    """Mean error per repeat, then mean, std and a ``confidence`` interval across repeats.

    The interval is Student's t over the repeat means, its lower end clipped
    at 0 (an error cannot be negative; the clip only bites when repeats
    disagree by orders of magnitude). A deterministic predictor (one repeat)
    gets std 0 and a zero-width interval. Invalid predictions (NaN errors) are
    left out of each repeat's mean and counted in ``invalid``; a repeat with no
    valid prediction at all is left out of ``repeats`` and of the statistics.
    """
    per_rep = (results.assign(_invalid=~valid(results, column))
               .groupby(list(by) + ["repeat"], sort=False)
               .agg(**{column: (column, "mean"), "size": (column, "size"), "invalid": ("_invalid", "sum")})
               .reset_index())
    from scipy import stats  # here: scipy.stats takes ~1 s to import, and most callers never need it

    rows = []
    for key, g in per_rep.groupby(list(by), sort=False):
        v = g[column].to_numpy()
        v = v[np.isfinite(v)]
        n = len(v)
        mean = v.mean() if n else np.nan
        std = v.std(ddof=1) if n > 1 else 0.0
        half = stats.t.ppf(0.5 + confidence / 2, n - 1) * std / np.sqrt(n) if n > 1 else 0.0
        row = dict(zip(by, key if isinstance(key, tuple) else (key,)))
        row.update(mean=mean, std=std, ci_low=max(0.0, mean - half) if n else np.nan, ci_high=mean + half,
                   repeats=n, predictions=int(g["size"].sum()), invalid=int(g["invalid"].sum()))
        rows.append(row)
    return pd.DataFrame(rows)


def summary_table(results: pd.DataFrame, column: str = "j3d_geodesic_m") -> pd.DataFrame:
    """One row per model: 3D error over repeats (mean, std, CI of the mean, median, RMSE),
    per-axis MAE / RMSE / bias in metres, all over the valid predictions, and ``invalid``: how
    many predictions were non-finite or off the globe (left out of every mean), rounded to 0.01."""
    s = repeat_summary(results, column).set_index("model")
    a = axis_summary(results).set_index("model")
    t = pd.DataFrame({"J3d mean (m)": s["mean"], "std": s["std"],
                      "95% CI low": s.ci_low, "95% CI high": s.ci_high,
                      "median": a.median_3d, "RMSE 3D": a.rmse_3d,
                      "MAE x": a.mae_north, "MAE y": a.mae_east, "MAE z": a.mae_up,
                      "RMSE x": a.rmse_north, "RMSE y": a.rmse_east, "RMSE z": a.rmse_up,
                      "bias x": a.bias_north, "bias y": a.bias_east, "bias z": a.bias_up,
                      "invalid": a["invalid"], "repeats": s.repeats})
    return t.round(2)


BRIEF = ["J3d mean (m)", "std", "95% CI of the mean", "median", "MAE x", "MAE y", "MAE z", "invalid", "repeats"]


def results_table(results: pd.DataFrame, columns=None) -> pd.DataFrame:
    """:func:`summary_table` in registry order, for the chapters.

    ``columns``: ``None`` for every column but ``repeats``; ``"brief"`` for
    :data:`BRIEF` (the CI as one "low–high" string); or a list of names.
    """
    from ..predictors import registry

    t = summary_table(results)
    t["95% CI of the mean"] = [f"{lo:.2f}–{hi:.2f}" for lo, hi in zip(t["95% CI low"], t["95% CI high"])]
    cols = ([c for c in t.columns if c not in ("repeats", "95% CI of the mean")] if columns is None
            else BRIEF if columns == "brief" else list(columns))
    return t.loc[registry.ordered(t.index), cols]
