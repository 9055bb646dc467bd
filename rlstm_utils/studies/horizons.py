"""``evaluate --horizons``: error and coverage per look-ahead on a user's own file.

At every scored point of ``evaluate`` -- the (trajectory, report time t) rows of its windows -- and
every look-ahead tau, each predictor predicts the position at t + tau from the window of reports
up to t (nothing later is in a window: the prediction is causal; a predictor that learns per track
as reports arrive, with ``update(track_ids, X, T)``, is replayed in time order). Every predictor
is scored on the same (trajectory, t, tau) set, fixed by the truth rule alone:

* the truth at t + tau is the report within ``EXACT_S`` (0.5 s) of it;
* else the linear interpolation between the two reports around it, when they are at most
  ``MAX_BRACKET_S`` (5 s) apart;
* else the point is not scored, and counted: ``n_gap`` (the reports around it are further apart)
  or ``n_past_end`` (t + tau lies after the trajectory's last report).

Coverage is the fraction of scored points whose truth lies within the predictor's error radius at
``tau``, horizontally and vertically apart. The radii come in from the caller (``cli.evaluate``
calibrates them the way ``follow`` does, on simulated flights, never on the user's file); a
predictor without radii, or with an infinite one (too few calibration errors at that look-ahead),
has no coverage (empty), never an invented one.
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..data import geo
from ..data.windows import Windows
from ..predictors import registry

log = logging.getLogger(__name__)

EXACT_S, MAX_BRACKET_S = 0.5, 5.0        # the truth rule (module docstring)
LEVEL = 0.9                              # the nominal coverage of the error radii
EXACT, INTERPOLATED, GAP, PAST_END = 0, 1, 2, 3
FILE = "horizons.csv"
COLUMNS = ("model", "kind", "horizon_s", "n_points", "n_invalid", "mean_3d_m", "median_3d_m", "p90_3d_m",
           "mean_h_m", "p90_h_m", "mean_v_m", "p90_v_m", "level", "radius_h_m", "radius_v_m", "coverage_h",
           "coverage_v", "n_exact", "n_interpolated", "n_gap", "n_past_end")


@dataclass(frozen=True)
class Request:
    """What ``evaluate --horizons`` asks for: the look-ahead ``seconds`` and ``predictors()``, called once
    the file has been read, returning the predictors (``name``, ``predict_at(X, T, tau_f) -> (N, H, 3)``)
    and their radii {name: (horizontal (H,), vertical (H,)) metres at ``seconds``, nominal ``level``}."""

    seconds: tuple
    predictors: Callable[[], tuple[list, dict]]
    level: float = LEVEL


def truth_at(times: np.ndarray, pts: np.ndarray, query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The truth rule on one trajectory: reports ``pts`` (n, 3) lat/lon/alt at increasing ``times`` (n,);
    returns positions (..., 3) at ``query`` (...) seconds, NaN where not scored, and each one's status
    (EXACT, INTERPOLATED, GAP or PAST_END)."""
    times, pts, q = np.asarray(times, float), np.asarray(pts, float), np.asarray(query, float)
    n = len(times)
    j = np.searchsorted(times, q)                       # times[j-1] < q <= times[j]
    lo, hi = np.clip(j - 1, 0, n - 1), np.clip(j, 0, n - 1)
    d_lo, d_hi = np.abs(q - times[lo]), np.abs(times[hi] - q)
    near = np.where(d_hi < d_lo, hi, lo)
    exact = np.minimum(d_lo, d_hi) <= EXACT_S
    inside = (j > 0) & (j < n)
    close = (times[hi] - times[lo]) <= MAX_BRACKET_S
    status = np.where(exact, EXACT, np.where(inside, np.where(close, INTERPOLATED, GAP), PAST_END))
    w = ((q - times[lo]) / np.maximum(times[hi] - times[lo], 1e-9))[..., None]
    a, b = pts[lo], pts[hi]
    step = b - a
    step[..., 1] = (step[..., 1] + 180.0) % 360.0 - 180.0          # the short way across the antimeridian
    between = a + w * step
    between[..., 1] = (between[..., 1] + 180.0) % 360.0 - 180.0
    out = np.where((status == EXACT)[..., None], pts[near], between)
    return np.where((status <= INTERPOLATED)[..., None], out, np.nan), status


def targets(win: Windows, seconds) -> tuple[np.ndarray, np.ndarray]:
    """The truth (N, K, 3) at ``seconds`` (K,) after each window's last report, and its status (N, K)."""
    seconds = np.asarray(seconds, float)
    Y = np.full((len(win), len(seconds), 3), np.nan)
    status = np.full((len(win), len(seconds)), PAST_END)
    for tid, rows in pd.Series(win.traj_id).groupby(win.traj_id, sort=False).indices.items():
        pts = win.points[tid]
        Y[rows], status[rows] = truth_at(pts[:, 3], pts[:, :3], win.T[rows, -1:] + seconds)
    return Y, status


def predictions(predictor, win: Windows, seconds) -> np.ndarray:
    """``predictor``'s positions (N, K, 3) at ``seconds`` after each window's last report, from that window
    alone; one that learns per track (``update``) sees the windows of each trajectory in time order."""
    tau = np.broadcast_to(np.asarray(seconds, float), (len(win), len(seconds)))
    X, T = np.asarray(win.X, float), np.asarray(win.T, float)
    w = getattr(predictor, "window", X.shape[1]) if getattr(predictor, "kind", "motion") == "learned" else X.shape[1]
    need = getattr(predictor, "min_points", w)           # one that takes shorter windows (the look-ahead network)
    w = min(w, X.shape[1]) if need <= X.shape[1] else w
    if w > X.shape[1]:
        raise ValueError(f"{predictor.name} needs windows of {w} reports; evaluate's hold {X.shape[1]}")
    X, T = X[:, -w:], T[:, -w:]
    if not hasattr(predictor, "update"):
        return np.asarray(predictor.predict_at(X, T, tau), float)
    if hasattr(predictor, "reset"):
        predictor.reset()                               # the file's tracks are new to it
    order = np.lexsort((win.t, pd.factorize(win.traj_id)[0]))
    rank = np.empty(len(win), int)
    rank[order] = pd.Series(win.traj_id[order]).groupby(win.traj_id[order], sort=False).cumcount().to_numpy()
    out = np.full(tau.shape + (3,), np.nan)
    for k in range(int(rank.max()) + 1 if len(win) else 0):   # the k-th window of every trajectory at once
        rows = np.flatnonzero(rank == k)
        predictor.update(list(win.traj_id[rows]), X[rows], T[rows])
        out[rows] = predictor.predict_at(X[rows], T[rows], tau[rows])
    return out


def errors(pred: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal and vertical errors (metres) of ``pred`` against ``truth`` (..., 3) lat/lon/alt."""
    e, n, _ = geo.geodetic_to_enu(pred[..., 0], pred[..., 1], pred[..., 2],
                                  truth[..., 0], truth[..., 1], truth[..., 2])
    return np.hypot(e, n), np.abs(pred[..., 2] - truth[..., 2])


def _p(v, q):
    return float(np.percentile(v, q)) if len(v) else np.nan


def _mean(v):
    return float(v.mean()) if len(v) else np.nan


def table(predictors, win: Windows, seconds, radii: dict | None = None, level: float = LEVEL) -> pd.DataFrame:
    """``horizons.csv``: one row per predictor and look-ahead (module docstring). ``n_invalid`` counts
    scored points where a prediction is not finite; they are in ``n_points`` and left out of the errors."""
    seconds = np.asarray(seconds, float)
    Y, status = targets(win, seconds)
    scored = status <= INTERPOLATED
    counts = {f"n_{name}": (status == code).sum(0) for name, code in
              (("exact", EXACT), ("interpolated", INTERPOLATED), ("gap", GAP), ("past_end", PAST_END))}
    rows = []
    for p in predictors:
        eh, ev = errors(predictions(p, win, seconds), Y)
        rh, rv = (np.asarray(r, float) for r in radii[p.name]) if p.name in (radii or {}) else (None, None)
        for k, tau in enumerate(seconds):
            ok = scored[:, k] & np.isfinite(eh[:, k]) & np.isfinite(ev[:, k])
            h, v = eh[ok, k], ev[ok, k]
            d = np.hypot(h, v)
            row = dict(model=p.name, kind=getattr(p, "kind", "") or _kind(p.name), horizon_s=tau,
                       n_points=int(scored[:, k].sum()), n_invalid=int((scored[:, k] & ~ok).sum()),
                       mean_3d_m=_mean(d), median_3d_m=_p(d, 50), p90_3d_m=_p(d, 90), mean_h_m=_mean(h),
                       p90_h_m=_p(h, 90), mean_v_m=_mean(v), p90_v_m=_p(v, 90), level=level)
            for axis, r, e in (("h", rh, h), ("v", rv, v)):
                finite = r is not None and np.isfinite(r[k])
                row[f"radius_{axis}_m"] = float(r[k]) if finite else np.nan
                row[f"coverage_{axis}"] = _mean(e <= r[k]) if finite else np.nan
            rows.append({**row, **{c: int(n[k]) for c, n in counts.items()}})
    for tau, gap, end in zip(seconds, counts["n_gap"], counts["n_past_end"]):
        if gap or end:
            log.info("look-ahead %g s: %d points not scored (%d in a gap > %g s between reports, %d past the "
                     "trajectory's last report)", tau, gap + end, gap, MAX_BRACKET_S, end)
    return pd.DataFrame(rows, columns=list(COLUMNS))


def _kind(name: str) -> str:
    return registry.kind(name) if name in registry.names() else ""


__all__ = ["COLUMNS", "EXACT_S", "FILE", "LEVEL", "MAX_BRACKET_S", "Request", "errors", "predictions", "table",
           "targets", "truth_at"]
