"""Figures of the alert chapter (notebook 08), saved through :func:`rlstm_utils.report.plots.save`.

* :func:`gallery` -- one flight of each pattern, seen from above, coloured by height;
* :func:`class_examples` -- one encounter of each alert class: the true separations against time, the
  loss of separation, the required warning, and the alert's life;
* :func:`tradeoff` -- failed alerts (missed + late + short) against incorrect alerts over the threshold,
  per detector, with the operating points chosen on validation;
* :func:`warning_times` -- the distribution of warning before each loss of separation, per detector;
* :func:`by_lookahead` -- error against look-ahead per pattern, and the spread's coverage.
"""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

COLOURS = {"cv": "tab:blue", "kf": "tab:green", "imm": "tab:purple", "mix": "tab:red", "lookahead": "tab:orange",
           "kf bare minima": "0.5", "kf radius 0.9": "k"}
CLASS_ORDER = ("correct", "short", "late", "missed", "incorrect")
PATTERN_MARKS = ("o", "s", "^", "v", "D", "x", "+")      # patterns in coverage panels (colours are predictors)


def gallery(flights: dict, title: str = ""):
    """``flights``: pattern -> true ENU path (T, 3)."""
    n = len(flights)
    fig, axes = plt.subplots(1, n, figsize=(2.6 * n, 2.9))
    for ax, (name, xyz) in zip(np.atleast_1d(axes), flights.items()):
        sc = ax.scatter(xyz[::5, 0], xyz[::5, 1], c=xyz[::5, 2], s=2, cmap="viridis", vmin=0, vmax=130)
        ax.plot(*xyz[0, :2], "k^", ms=5)
        span = np.ptp(xyz[:, :2], axis=0).max() * 1.1 + 20
        mid = (xyz[:, :2].max(0) + xyz[:, :2].min(0)) / 2
        ax.set(title=name, xticks=[], yticks=[], aspect="equal", xlim=(mid[0] - span / 2, mid[0] + span / 2),
               ylim=(mid[1] - span / 2, mid[1] + span / 2))
        ax.set_xlabel(f"{span:.0f} m across", fontsize=8)
    fig.colorbar(sc, ax=axes, shrink=0.8, label="height (m)")
    fig.suptitle(title)
    return fig


def _separation(a, b):
    (ta, pa), (tb, pb) = a, b
    shift = int(round((tb[0] - ta[0]) / 0.2))
    ia = np.arange(len(ta))
    ib = ia - shift
    ok = (ib >= 0) & (ib < len(tb))
    ia, ib = ia[ok], ib[ok]
    return ta[ia], np.hypot(*(pa[ia, :2] - pb[ib, :2]).T), np.abs(pa[ia, 2] - pb[ib, 2])


def class_examples(examples, t_req: float = 15.0, min_h: float = 50.0, min_v: float = 15.0, allowed: float = 3.0):
    """``examples``: (class, truth row, alert (up, down) intervals, path a, path b) per panel. ``allowed``: the
    separation (in minima) within which an alert is never incorrect (:mod:`.alert_classes`)."""
    fig, axes = plt.subplots(1, len(examples), figsize=(3.3 * len(examples), 3.4), sharey=True)
    for ax, (cls, row, ups, pa, pb) in zip(np.atleast_1d(axes), examples):
        t, h, v = _separation(pa, pb)
        t0 = row.los_start if row.los else row.t_cpa
        sev = np.maximum(h / min_h, v / min_v)
        ax.semilogy(t - t0, sev, color="k", lw=1.2, label="separation")
        ax.axhline(1, color="tab:red", lw=0.8, label="minima (50 m, 15 m)")
        ax.axhline(allowed, color="0.5", ls=":", lw=0.9, label=f"{allowed:g}x minima (alerts below: never incorrect)")
        lo, hi = -90.0, 40.0
        for k, (up, down) in enumerate(ups):
            ax.axvspan(up - t0, min(down, t[-1]) - t0, color="tab:orange", alpha=0.35, lw=0,
                       label="alert up" if k == 0 else None)
            lo, hi = min(lo, up - t0 - 10), max(hi, min(down, t[-1]) - t0 + 10)
        if row.los:
            ax.axvline(-t_req, color="tab:red", ls="--", lw=0.8, label=f"{t_req:g} s before the loss")
        ax.set(xlim=(max(lo, t[0] - t0), min(hi, t[-1] - t0)), title=f"{cls}: {row.pattern_a} / {row.pattern_b}",
               xlabel="s from the loss of separation" if row.los else "s from the closest approach")
        ax.title.set_fontsize(9)
    first = np.atleast_1d(axes)[0]
    first.set_ylabel("separation / minima\nmax(h / 50 m, v / 15 m)")
    handles = {lb: hd for ax in np.atleast_1d(axes) for hd, lb in zip(*ax.get_legend_handles_labels())}
    fig.legend(handles.values(), handles.keys(), fontsize=7, loc="lower center", ncol=len(handles), frameon=False)
    fig.suptitle("One encounter of each class: the pair's true separation and the alert's life")
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    return fig


def tradeoff(curves: pd.DataFrame, chosen: dict, points: pd.DataFrame | None = None, t_req: float = 15.0):
    """Failed against incorrect alert rates over the threshold, validation and test side by side."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, name in zip(axes, ("validation", "test")):
        c = curves[(curves.set == name) & (curves.t_req_s == t_req)]
        for det, g in c.groupby("detector", sort=False):
            col = COLOURS.get(det, None)
            ax.plot(g.incorrect_rate, g.failed_rate, "-o", ms=3, color=col, label=det)
            at = g[np.isclose(g.p_alert, chosen.get(det, np.nan))]
            ax.plot(at.incorrect_rate, at.failed_rate, "s", ms=9, mfc="none", color=col)
        radius = points[(points.t_req_s == t_req) & points.p_alert.isna()] if points is not None else points
        if radius is not None and name == "test":
            for r in radius.itertuples():
                ax.plot(r.incorrect_rate, r.failed_rate, "D", color=COLOURS.get(r.detector, "0.3"), label=r.detector)
        shown = radius is not None and len(radius) and name == "test"
        ax.set(title=f"{name} encounters" + (" (diamonds: the radius probes)" if shown else ""),
               xlabel="incorrect alerts per encounter", xlim=(-0.005, None))
        ax.grid(alpha=0.3)
    axes[0].set(ylabel=f"missed + late + short per loss ({t_req:g} s)", ylim=(0, 1.02))
    axes[1].legend(fontsize=8)
    fig.suptitle("The trade-off over the alert threshold: a higher threshold moves a curve left and up "
                 "(squares: the operating points chosen on validation)", fontsize=10)
    return fig


def warning_times(warnings: pd.DataFrame, marks=(15.0, 25.0)):
    """Empirical distribution of the warning before each loss of separation: the loss's start minus the pair's
    first alert (an alert that dropped before the loss, a short one, counts from its start; missed: none)."""
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for det, g in warnings.groupby("detector", sort=False):
        w = np.sort(np.nan_to_num(g.warning_s.to_numpy(float), nan=-np.inf))
        ax.step(w, 1 - np.arange(len(w)) / len(w), where="post", color=COLOURS.get(det), label=det)
    for m in marks:
        ax.axvline(m, color="0.6", ls="--", lw=0.8)
    ax.set(xlim=(-10, 120), ylim=(0, 1.02), xlabel="warning before the loss of separation (s)",
           ylabel="share of losses whose first alert\ncame at least this early")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def by_lookahead(errors: pd.DataFrame, coverage_of: str = "kf"):
    """Mean 3D error against look-ahead per pattern (one panel each), and ``coverage_of``'s coverage."""
    pats = [p for p in errors.mission.unique() if p != "all"]
    cols = 4
    rows = int(np.ceil((len(pats) + 2) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(13, 3.3 * rows))
    axes = axes.ravel()
    for ax, pat in zip(axes, pats):
        for det, g in errors[errors.mission == pat].groupby("predictor", sort=False):
            ax.plot(g.lag_s, g.mean_3d_m, "-o", ms=2.5, color=COLOURS.get(det), label=det)
        ax.set(title=f"{pat}: mean 3D error (m)", xlabel="look-ahead (s)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    cov = errors[errors.predictor == coverage_of]
    for ax, col, name in ((axes[len(pats)], "coverage_h", "horizontal"), (axes[len(pats) + 1], "coverage_v",
                                                                         "vertical")):
        for k, (pat, g) in enumerate(cov.groupby("mission", sort=False)):
            ax.plot(g.lag_s, g[col], marker=PATTERN_MARKS[k % len(PATTERN_MARKS)], ms=3.5, mfc="none",
                    lw=2.5 if pat == "all" else 1, color="k" if pat == "all" else "0.35", label=pat,
                    ls="-" if pat == "all" else (0, (1 + k % 3, 1.5)))
        level = float(cov.level.iloc[0])
        ax.axhspan(level - 0.02, level + 0.02, color="tab:green", alpha=0.2)
        ax.set(title=f"{coverage_of} only: {name} coverage", xlabel="look-ahead (s)", ylim=(0.4, 1.0))
        ax.grid(alpha=0.3)
    axes[len(pats) + 1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5), title="pattern")
    for ax in axes[len(pats) + 2:]:
        ax.set_visible(False)
    fig.tight_layout()
    return fig


__all__ = ["by_lookahead", "class_examples", "gallery", "tradeoff", "warning_times"]
