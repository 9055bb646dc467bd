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
from scipy import stats

from . import geo

LAT_M, LON_M = 114_100.0, 89_900.0   # the paper's metres per degree


def point_errors(pred, true) -> dict:
    """Errors of predictions ``pred`` against ``true``, both (..., 3) lat/lon/alt.

    A prediction off the globe (|lat| > 90, which a network extrapolating far
    outside its training range can output) is moved onto it before the
    geodesic error is computed (latitude clipped, longitude wrapped) so that
    it still counts, with an error of thousands of kilometres, instead of
    becoming NaN; ``on_globe`` flags which predictions needed no such move.
    """
    pred, true = np.array(pred, float), np.asarray(true, float)
    on_globe = (np.abs(pred[..., 0]) <= 90) & np.isfinite(pred).all(-1)
    pred[..., 0] = np.clip(np.nan_to_num(pred[..., 0], nan=90.0, posinf=90.0, neginf=-90.0), -90, 90)
    pred[..., 1] = (np.nan_to_num(pred[..., 1]) + 180.0) % 360.0 - 180.0
    pred[..., 2] = np.nan_to_num(pred[..., 2], nan=1e7, posinf=1e7, neginf=-1e7)
    jx, jy, jz = (pred - true)[..., 0], (pred - true)[..., 1], (pred - true)[..., 2]
    e, n, u = geo.geodetic_to_enu(pred[..., 0], pred[..., 1], pred[..., 2],
                                  true[..., 0], true[..., 1], true[..., 2])
    return dict(
        jx_deg=jx, jy_deg=jy, jz_m=jz,
        north_m=n, east_m=e, up_m=u,
        j3d_printed=np.sqrt((jx / LAT_M) ** 2 + (jy / LON_M) ** 2 + jz ** 2),
        j3d_paper_m=np.sqrt((jx * LAT_M) ** 2 + (jy * LON_M) ** 2 + jz ** 2),
        j3d_geodesic_m=np.sqrt(e ** 2 + n ** 2 + u ** 2),
        on_globe=on_globe,
    )


J3D = {"printed": "j3d_printed", "paper": "j3d_paper_m", "geodesic": "j3d_geodesic_m"}
# x and y are the East-North-Up components at the true point; z is the altitude difference
# itself (Jz): for a miss of many kilometres the ENU "up" would be mostly Earth curvature
AXES = {"x (north)": "north_m", "y (east)": "east_m", "z (up)": "jz_m"}


def two_step_mean(results: pd.DataFrame, column: str = "j3d_geodesic_m") -> pd.DataFrame:
    r"""Eq. (8): :math:`\bar{J3d}_t = (J3d_{t+1} + J3d_{t+2}) / 2` for every prediction step."""
    keys = [c for c in ("dataset", "model", "repeat", "traj_id", "t") if c in results]
    return results.groupby(keys, sort=False)[column].mean().reset_index()


def axis_summary(results: pd.DataFrame, by=("model",)) -> pd.DataFrame:
    """Per-axis MAE, RMSE and bias (signed mean, the paper's eqs. 9-11), metres.

    x north and y east (ENU at the true point), z the altitude difference;
    also the 3D RMSE and median, and how many predictions were off the globe.
    """
    rows = []
    for key, g in results.groupby(list(by), sort=False):
        row = dict(zip(by, key if isinstance(key, tuple) else (key,)))
        for name, col in zip(("north", "east", "up"), AXES.values()):
            v = g[col].to_numpy()
            row[f"mae_{name}"] = np.abs(v).mean()
            row[f"rmse_{name}"] = np.sqrt((v ** 2).mean())
            row[f"bias_{name}"] = v.mean()
        row["rmse_3d"] = np.sqrt((g.j3d_geodesic_m.to_numpy() ** 2).mean())
        row["median_3d"] = float(np.median(g.j3d_geodesic_m.to_numpy()))
        if "on_globe" in g:
            row["off_globe"] = int((~g.on_globe.astype(bool)).sum())
        rows.append(row)
    return pd.DataFrame(rows)


def repeat_summary(results: pd.DataFrame, column: str = "j3d_geodesic_m", by=("model",),
                   confidence: float = 0.95) -> pd.DataFrame:
    """Mean error per repeat, then mean, std and a ``confidence`` interval across repeats.

    The interval is Student's t over the repeat means, its lower end clipped
    at 0 (an error cannot be negative; the clip only bites when repeats
    disagree by orders of magnitude). A deterministic predictor (one repeat)
    gets std 0 and a zero-width interval.
    """
    per_rep = (results.groupby(list(by) + ["repeat"], sort=False)[column]
               .agg(["mean", "size"]).rename(columns={"mean": column}).reset_index())
    rows = []
    for key, g in per_rep.groupby(list(by), sort=False):
        v = g[column].to_numpy()
        n = len(v)
        std = v.std(ddof=1) if n > 1 else 0.0
        half = stats.t.ppf(0.5 + confidence / 2, n - 1) * std / np.sqrt(n) if n > 1 else 0.0
        row = dict(zip(by, key if isinstance(key, tuple) else (key,)))
        row.update(mean=v.mean(), std=std, ci_low=max(0.0, v.mean() - half), ci_high=v.mean() + half,
                   repeats=n, predictions=int(g["size"].sum()))
        rows.append(row)
    return pd.DataFrame(rows)


def summary_table(results: pd.DataFrame, column: str = "j3d_geodesic_m") -> pd.DataFrame:
    """One row per model: 3D error over repeats (mean, std, CI of the mean, median, RMSE),
    per-axis MAE / RMSE / bias in metres and the off-globe count, rounded to 0.01."""
    s = repeat_summary(results, column).set_index("model")
    a = axis_summary(results).set_index("model")
    t = pd.DataFrame({"J3d mean (m)": s["mean"], "std": s["std"],
                      "95% CI low": s.ci_low, "95% CI high": s.ci_high,
                      "median": a.median_3d, "RMSE 3D": a.rmse_3d,
                      "MAE x": a.mae_north, "MAE y": a.mae_east, "MAE z": a.mae_up,
                      "RMSE x": a.rmse_north, "RMSE y": a.rmse_east, "RMSE z": a.rmse_up,
                      "bias x": a.bias_north, "bias y": a.bias_east, "bias z": a.bias_up,
                      "off globe": a.get("off_globe", 0), "repeats": s.repeats})
    return t.round(2)


BRIEF = ["J3d mean (m)", "std", "95% CI of the mean", "median", "MAE x", "MAE y", "MAE z", "repeats"]


def results_table(results: pd.DataFrame, columns=None) -> pd.DataFrame:
    """:func:`summary_table` in registry order, for the chapters.

    ``columns``: ``None`` for every column but ``repeats``; ``"brief"`` for
    :data:`BRIEF` (the CI as one "low–high" string); or a list of names.
    """
    from .predictors import registry

    t = summary_table(results)
    t["95% CI of the mean"] = [f"{lo:.2f}–{hi:.2f}" for lo, hi in zip(t["95% CI low"], t["95% CI high"])]
    cols = ([c for c in t.columns if c not in ("repeats", "95% CI of the mean")] if columns is None
            else BRIEF if columns == "brief" else list(columns))
    return t.loc[registry.ordered(t.index), cols]
