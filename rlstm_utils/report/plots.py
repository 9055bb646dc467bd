"""Figures. Every figure is saved through :func:`save` under ``reports/figures/``
with a name that follows the paper (``fig3a_...``, ``fig4_...``)."""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ..data import geo
from ..predictors import registry


def save(fig, name: str, store, dpi: int = 130) -> Path:
    """Save ``fig`` as ``reports/figures/<name>_<dataset>.png`` and return the path."""
    path = store.figures / f"{name}_{store.dataset}.png"
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    return path


def trajectory_map(df: pd.DataFrame, split: pd.DataFrame | None = None, ax=None, title=""):
    """Ground tracks (lon, lat); test trajectories in red when ``split`` is given."""
    ax = ax or plt.subplots(figsize=(6, 5))[1]
    test = set(split.traj_id[split.extended_test.astype(str) == "True"]) if split is not None else set()
    for tid, g in df.groupby("traj_id", sort=False):
        ax.plot(g.lon, g.lat, lw=0.8, color="tab:red" if tid in test else "tab:blue", alpha=0.7)
    ax.set(xlabel="longitude (deg)", ylabel="latitude (deg)", title=title)
    if split is not None:
        ax.plot([], [], color="tab:blue", label="train / unused")
        ax.plot([], [], color="tab:red", label="held-out test")
        ax.legend(loc="best", fontsize=8)
    ax.set_aspect(1 / np.cos(np.radians(df.lat.mean())))
    ax.ticklabel_format(useOffset=False)          # degrees as they are, not "+1.2e2"
    _few_ticks(ax.xaxis, ax.yaxis)
    return ax


def _few_ticks(*axes, n: int = 4) -> None:
    """At most ``n`` ticks on each axis: degrees written out in full (5 decimals on a small region) would run into
    each other."""
    from matplotlib.ticker import MaxNLocator

    for axis in axes:
        axis.set_major_locator(MaxNLocator(nbins=n))


def regions(df: pd.DataFrame, gap_km: float = 100.0) -> list:
    """The trajectories grouped into regions: two trajectories whose centres lie within
    ``gap_km`` of each other (directly or through others) share one. Returns lists of
    ``traj_id``, the most populous region first."""
    from scipy.cluster.hierarchy import fcluster, linkage

    centre = df.groupby("traj_id", sort=False)[["lat", "lon"]].mean()
    if len(centre) < 2:
        return [list(centre.index)]
    lat0 = np.radians(centre.lat.mean())
    xy = np.c_[centre.lon * np.cos(lat0), centre.lat] * 111.2          # km, equirectangular
    label = fcluster(linkage(xy, "single"), gap_km, criterion="distance")
    groups = [list(centre.index[label == k]) for k in np.unique(label)]
    return sorted(groups, key=len, reverse=True)


def region_maps(df: pd.DataFrame, split: pd.DataFrame | None = None, title="", gap_km: float = 100.0):
    """:func:`trajectory_map` with one panel per region (see :func:`regions`), each at its own
    scale: flights hundreds of km apart would otherwise shrink to specks on one map."""
    groups = regions(df, gap_km)
    n = len(groups)
    cols = min(n, 3)
    rows = -(-n // cols)
    parts = [df[df.traj_id.isin(ids)] for ids in groups]
    km = [((g.lon.max() - g.lon.min()) * 111.2 * np.cos(np.radians(g.lat.mean())),
           (g.lat.max() - g.lat.min()) * 111.2) for g in parts]
    # one row: each panel as wide as its region's shape asks (within limits), so none is a sliver
    widths = [float(np.clip(e / max(nn, 1e-3), 0.7, 2.2)) for e, nn in km] if rows == 1 else [1.0] * cols
    fig, axes = plt.subplots(rows, cols, squeeze=False, gridspec_kw=dict(width_ratios=widths),
                             figsize=(6, 5) if n == 1 else (max(3.6 * sum(widths), 9), 4.4 * rows))
    test = set(split.traj_id[split.extended_test.astype(str) == "True"]) if split is not None else set()
    for k, (ax, ids, g, (km_e, km_n)) in enumerate(zip(axes.flat, groups, parts, km)):
        trajectory_map(g, split if k == 0 else None, ax=ax)
        if k > 0:                                   # the legend once, the colours everywhere
            for line, tid in zip(ax.lines, g.traj_id.unique()):
                line.set_color("tab:red" if tid in test else "tab:blue")
        n_test = len(test & set(ids))
        where = f"around {g.lat.mean():.1f}°N {g.lon.mean():.1f}°E\n" if n > 1 else ""
        head = f"{title}\n" if n == 1 and title else ""
        ax.set_title(f"{head}{where}{len(ids)} trajector{'y' if len(ids) == 1 else 'ies'}"
                     + (f" ({n_test} held out)" if split is not None else "")
                     + f", {km_e:.0f} × {km_n:.0f} km", fontsize=9 if n > 1 else None)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    if n > 1:
        fig.suptitle(f"{title} — {n} regions, each at its own scale" if title else
                     f"{n} regions, each at its own scale")
    fig.tight_layout()
    return fig


def trajectories_3d(df: pd.DataFrame, n: int = 12, title=""):
    """A few trajectories of the most populous region (:func:`regions`) in 3D, local metres around their centre:
    flights hundreds of km apart would shrink to specks in one box."""
    fig = plt.figure(figsize=(6.5, 5))
    ax = fig.add_subplot(projection="3d")
    shown = regions(df)[0][:n]
    df = df[df.traj_id.isin(shown)]
    lat0, lon0 = df.lat.mean(), df.lon.mean()
    for tid in shown:
        g = df[df.traj_id == tid]
        e, nn, _ = geo.geodetic_to_enu(g.lat, g.lon, 0.0, lat0, lon0, 0.0)
        ax.plot(e / 1000, nn / 1000, g.alt, lw=1)
    ax.set(xlabel="east (km)", ylabel="north (km)", zlabel="altitude (m)", title=title)
    return fig


def intervals_and_speeds(df: pd.DataFrame, title=""):
    """Broadcast interval and ground speed distributions."""
    dt = df.groupby("traj_id", sort=False).t.diff().dropna()
    speed = pd.concat([pd.Series(geo.ground_speed(g.lat, g.lon, g.t))
                       for _, g in df.groupby("traj_id", sort=False)]).dropna()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
    axes[0].hist(dt.clip(upper=12), bins=np.arange(0, 12.25, 0.25), color="tab:blue")
    axes[0].axvline(dt.median(), color="k", ls="--", label=f"median {dt.median():.2f} s")
    axes[0].set(xlabel="interval between reports (s, clipped at 12)", ylabel="reports", title=title)
    axes[0].legend()
    axes[1].hist(speed.clip(upper=120), bins=60, color="tab:green")
    axes[1].set(xlabel="ground speed between reports (m/s)", ylabel="reports")
    fig.tight_layout()
    return fig


def cleaning_effect(summary: pd.DataFrame, title=""):
    """Points and trajectories remaining after each cleaning rule."""
    fig, ax = plt.subplots(figsize=(9, 3.4))
    x = np.arange(len(summary))
    ax.bar(x, summary.points, color="tab:blue")
    ax.set_xticks(x, summary.rule, rotation=30, ha="right")
    ax.set_ylabel("points remaining")
    ax2 = ax.twinx()
    ax2.plot(x, summary.trajectories, "o-", color="tab:red")
    ax2.set_ylabel("trajectories", color="tab:red")
    ax.set_title(title)
    fig.tight_layout()
    return fig


def distributions(before: np.ndarray, after: np.ndarray, names=("lat", "lon", "alt"), units=("deg", "deg", "m")):
    """Histograms per coordinate, raw (top) and normalised (bottom)."""
    fig, axes = plt.subplots(2, 3, figsize=(11, 5.5))
    for k, (name, unit) in enumerate(zip(names, units)):
        axes[0, k].hist(before[:, k], bins=50, color="tab:gray")
        axes[0, k].set(title=f"{name} (raw)", xlabel=f"{name} ({unit})")
        axes[0, k].ticklabel_format(axis="x", useOffset=False)         # 120.02, not 0.02 + 1.2e2
        axes[1, k].hist(after[:, k], bins=50, color="tab:blue")
        axes[1, k].set(title=f"{name}* (Z-score)", xlabel=f"{name}* (standard deviations)")
    for ax in axes[:, 0]:
        ax.set_ylabel("reports")
    fig.tight_layout()
    return fig


def loss_curves(curves: dict, title=""):
    """Smoothed training loss per model: mean over repeats with min-max band."""
    fig, ax = plt.subplots(figsize=(7, 3.8))
    for arch, c in curves.items():
        x = np.arange(len(c))
        ax.plot(x, c.mean(1), label=registry.label(arch), color=registry.colour(arch))
        ax.fill_between(x, c.min(1), c.max(1), alpha=0.2, color=registry.colour(arch))
    ax.set(yscale="log", xlabel="iteration", ylabel="loss alpha (eq. 12), running mean", title=title)
    ax.legend()
    return fig


def fig3a(traj: pd.DataFrame, pred: np.ndarray, steps: np.ndarray, title="Predicted trajectory of T1"):
    """Paper Fig. 3a: OTP, PTP (from the 18th point on) and their ground projections.

    ``pred`` (n_steps, horizon, 3): predictions made at ``steps``; the one-step
    predictions (t+1) form the PTP curve, as in the paper.
    """
    fig = plt.figure(figsize=(7, 5.5))
    ax = fig.add_subplot(projection="3d")
    p = pred[:, 0]
    z0 = min(traj.alt.min(), p[:, 2].min()) - 0.1 * (traj.alt.max() - traj.alt.min() + 1)
    ax.plot(traj.lon, traj.lat, traj.alt, "o-", ms=2.5, color="tab:blue", label="OTP (original)")
    ax.plot(p[:, 1], p[:, 0], p[:, 2], "^", ms=3, color="tab:red", label="PTP (predicted, t+1)")
    ax.plot(traj.lon, traj.lat, np.full(len(traj), z0), color="tab:blue", alpha=0.5, lw=1, label="GPOTP")
    ax.plot(p[:, 1], p[:, 0], np.full(len(p), z0), ".", ms=2, color="tab:red", alpha=0.6, label="GPPTP")
    ax.set(xlabel="longitude (deg)", ylabel="latitude (deg)", zlabel="altitude (m)", title=title)
    ax.ticklabel_format(useOffset=False)
    _few_ticks(ax.xaxis, ax.yaxis, n=3)
    ax.legend(loc="upper left", fontsize=8)
    return fig


def fig3b(step_error: pd.DataFrame, title="Average prediction error of T1 in 3D"):
    """Paper Fig. 3b: eq. (8) two-step mean 3D error at each prediction step.

    ``step_error``: columns ``t``, ``mean`` and optionally ``min``/``max`` (across repeats).
    """
    fig, ax = plt.subplots(figsize=(7, 3.6))
    x = np.arange(1, len(step_error) + 1)
    ax.plot(x, step_error["mean"], "o-", color="tab:red", label="RLSTM, mean over repeats")
    if "min" in step_error:
        ax.fill_between(x, step_error["min"], step_error["max"], color="tab:red", alpha=0.2,
                        label="range over repeats")
    ax.set(xlabel="prediction time step", ylabel="average 3D error (m)", title=title)
    ax.legend()
    return fig


def fig4(summary: pd.DataFrame, per_repeat: pd.DataFrame, title="Average prediction error of different algorithms"):
    """Paper Fig. 4: mean 3D error per predictor, with each repeat as a dot and a 95 % interval."""
    order = registry.ordered(summary.model)
    s = summary.set_index("model").loc[order]
    fig, ax = plt.subplots(figsize=(8, 4))
    x = np.arange(len(order))
    ax.bar(x, s["mean"], color=[registry.colour(m) for m in order], alpha=0.8)
    ax.errorbar(x, s["mean"], yerr=[s["mean"] - s.ci_low, s.ci_high - s["mean"]], fmt="none",
                ecolor="k", capsize=4, label="95 % CI of the mean over repeats (Student t)")
    tops = []                        # the highest mark of each column: bar, CI whisker, dots
    for k, m in enumerate(order):
        v = per_repeat[per_repeat.model == m].iloc[:, -1].to_numpy()
        ax.plot(np.full(len(v), k) + np.linspace(-0.15, 0.15, len(v)), v, "k.", ms=4)
        tops.append(np.nanmax([s["mean"].iloc[k], s.ci_high.iloc[k], *v]))
    ax.set_xticks(x, [registry.label(m) for m in order], rotation=20)
    ax.set(ylabel="mean 3D error (m, geodesic)", title=title)
    _log_if_wide(ax, s["mean"])
    for k, (v, top) in enumerate(zip(s["mean"], tops)):     # the value above everything in its column
        ax.annotate(_value_label(v), (k, top), xytext=(0, 4), textcoords="offset points",
                    ha="center", va="bottom", fontsize=8)
    lo, hi = ax.get_ylim()
    top = np.nanmax(tops)
    ax.set_ylim(lo, max(hi, top * 12 if ax.get_yscale() == "log" else top * 1.25))   # room for the labels
    ax.legend(loc="best", fontsize=8)
    return fig


def _value_label(v: float) -> str:
    """A bar's value, short enough not to run into its neighbours: 61.5, 671.8, 24,667."""
    return f"{v:.1f}" if abs(v) < 1000 else f"{v:,.0f}"


def _log_if_wide(ax, values, ratio=30.0):
    """Log scale when the bars span more than ``ratio``: small ones stay visible."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v) & (v > 0)]
    if len(v) and v.max() / v.min() > ratio:
        ax.set_yscale("log")
        ax.set_ylabel(ax.get_ylabel() + ", log scale")


def fig5(per_traj: pd.DataFrame, title="Average prediction error of each test trajectory"):
    """Paper Fig. 5: grouped bars, one group per test trajectory T1..T7."""
    order = registry.ordered(per_traj.model)
    names = sorted(per_traj.test_name.unique(), key=lambda s: int(s[1:]))
    fig, ax = plt.subplots(figsize=(10, 4))
    w = 0.8 / len(order)
    for k, m in enumerate(order):
        g = per_traj[per_traj.model == m].set_index("test_name").reindex(names)
        ax.bar(np.arange(len(names)) + k * w - 0.4 + w / 2, g["mean"], w, yerr=g.get("std"),
               color=registry.colour(m), label=registry.label(m), capsize=1.5, error_kw=dict(lw=0.6))
    ax.axhline(10, color="k", ls=":", lw=1, label="10 m")
    ax.set_xticks(np.arange(len(names)), names)
    ax.set(ylabel="mean 3D error (m, geodesic)", title=title)
    _log_if_wide(ax, per_traj["mean"])
    ax.legend(ncol=5, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.08))
    return fig


def latency(step_seconds: np.ndarray, active: np.ndarray, interval_s: float = 2.0, title=""):
    """Wall time of each online step against the broadcast interval."""
    fig, ax = plt.subplots(figsize=(7, 3.4))
    step = np.arange(1, len(step_seconds) + 1)                # 1: the first prediction, as in Fig. 3b
    ax.plot(step, step_seconds, ".-", label="retrain + predict, all active copies")
    ax.axhline(interval_s, color="tab:red", ls="--", label=f"broadcast interval {interval_s:g} s")
    ax.set(xlabel="prediction time step (1 = the first prediction)", ylabel="seconds", yscale="log", title=title)
    ax2 = ax.twinx()
    ax2.plot(step, active, color="tab:gray", alpha=0.5)
    ax2.set_ylabel("copies in the ensemble", color="tab:gray")
    ax.legend(fontsize=8)
    return fig


def lookahead(res: pd.DataFrame, bins=(0, 3, 6, 9, 12, 15, 18, 21, 24, 27, 30, 36), title=""):
    """Mean 3D error against look-ahead time (s), one line per predictor (chapter 6)."""
    b = pd.cut(res.lookahead_s, list(bins))
    curve = res.groupby(["model", b], observed=True).j3d_geodesic_m.mean().unstack(0)
    x = [iv.mid for iv in curve.index]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for m in registry.ordered(curve.columns):
        ax.plot(x, curve[m], "o-", ms=3, color=registry.colour(m), label=registry.label(m))
    ax.set(xlabel="look-ahead time (s)", ylabel="mean 3D error (m)", title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


FORMULATIONS = {"next": "next: the next two reports, their times unknown (the paper's question)",
                "at": "at: the positions at the next two reports' given times"}


def ablation(table: pd.DataFrame, title=""):
    """Horizontal bars of mean 3D error per predictor (chapter 6's ablation), one panel per formulation:
    ``next`` and ``at`` answer different questions, so their bars are compared only within a panel."""
    forms = list(dict.fromkeys(table.formulation))
    sizes = [int((table.formulation == f).sum()) for f in forms]
    fig, axes = plt.subplots(len(forms), 1, sharex=True, squeeze=False, gridspec_kw=dict(height_ratios=sizes),
                             figsize=(7, 0.32 * len(table) + 0.9 + 0.5 * len(forms)))
    for ax, f in zip(axes[:, 0], forms):
        part = table[table.formulation == f]
        ax.barh(range(len(part)), part["mean"], xerr=part["std"], color=[registry.colour(m) for m in part.model],
                alpha=0.85, capsize=2)
        ax.set_yticks(range(len(part)), [registry.label(m) for m in part.model], fontsize=8)
        ax.invert_yaxis()
        ax.set_title(FORMULATIONS.get(f, f), fontsize=9, loc="left")
        ax.grid(axis="x", alpha=0.3)
    axes[-1, 0].set_xlabel("mean 3D error (m), ± std over repeats")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def _plain_log_labels(axis) -> None:
    """A log axis labelled in plain numbers (1,000 not 10³) at 1, 2 and 5 times each power of ten only, so that
    the labels of a range narrower than a decade do not run into each other."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:,.0f}" if v >= 1 else f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def iterations(table: pd.DataFrame, paper: str | None = None, title="", interval_s: float = 2.0):
    """Mean error against the UAVs one machine follows in real time (log x), one marker per variant with its std
    across repeats as error bar and its name in the legend (no labels on the points to overlap)
    (:func:`rlstm_utils.studies.budget.iterations_table`); ``paper`` (default the first row) highlighted."""
    paper = table.variant.iloc[0] if paper is None else paper
    fig, ax = plt.subplots(figsize=(8, 3.8))
    kinds = {"k=": ("o", "tab:blue"), "stop": ("s", "tab:green"), "skip": ("D", "tab:purple")}
    shades = {}
    for _, r in table.iterrows():
        kind = next((k for k in kinds if r.variant.startswith(k)), None)
        marker, colour = kinds.get(kind, ("o", "tab:gray"))
        main = r.variant == paper
        shades[kind] = shades.get(kind, -1) + (not main)
        alpha = 1.0 if main else max(0.45, 1.0 - 0.25 * shades[kind])          # one kind's variants told apart
        ax.errorbar(r.uavs_realtime, r.mean_m, yerr=r.std_m, fmt="*" if main else marker, ms=14 if main else 7,
                    color="tab:red" if main else colour, alpha=alpha, capsize=3, zorder=3 if main else 2,
                    label=f"{r.variant} ({r.iters_per_report:.3g} it./report)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    for axis in (ax.xaxis, ax.yaxis):
        _plain_log_labels(axis)
    ax.set(xlabel=f"UAVs followed in real time at {interval_s:g} s (log)", ylabel="mean 3D error (m, log), T1..T7",
           title=title)
    ax.grid(True, which="both", alpha=0.3)
    ax.margins(x=0.15, y=0.12)
    ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
    fig.tight_layout()
    return fig
