"""Figures of the surveillance chapter (notebook 07), saved through :func:`rlstm_utils.report.plots.save`.

Every map is drawn on the service's own plane (:class:`rlstm_utils.surveillance.tracks.Grid`: metres east and
north of the feed's first report, shown in km), so the sub-airspace cells and ids are
those the alerts name.

* :func:`fig1_system` -- the paper's Fig. 1 from the actual scenario: sub-airspaces with
  their ground stations, the data processing centre, the UAVs and their ADS-B OUT;
* :func:`alert_map` -- tracks, true losses of separation and alerts, one panel per run;
* :func:`alert_timeline` -- per pair, the true loss-of-separation interval and each run's
  alert life (new, update, closed);
* :func:`scores` -- false alerts and warning time per detector and level;
* :func:`latency` -- latency per report and realtime factor against the number of UAVs.
"""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.patches import FancyBboxPatch, Rectangle

from ..feeds.sbs import hex_idents
from .scenario_study import alerts_frame

ROLE_COLOURS = {"conflict": "tab:red", "near_miss": "tab:orange", "distractor": "tab:blue"}
ROLE_LABELS = {"conflict": "planned conflict", "near_miss": "near miss", "distractor": "distractor (formation)"}


def _km(grid, lat, lon):
    x, y = grid.xy(np.asarray(lat, float), np.asarray(lon, float))
    return np.asarray(x) / 1e3, np.asarray(y) / 1e3


def _cells(grid, df):
    """(column, row) of every cell a report of ``df`` lies in."""
    x, y = grid.xy(df.lat.to_numpy(float), df.lon.to_numpy(float))
    i = np.floor(np.asarray(x) / grid.g_m + 0.5).astype(int)
    j = np.floor(np.asarray(y) / grid.g_m + 0.5).astype(int)
    return sorted(set(zip(i.tolist(), j.tolist())))


def _tracks(ax, df, grid, lw=0.9, alpha=0.55):
    for _, g in df.groupby("traj_id", sort=True):
        x, y = _km(grid, g.lat, g.lon)
        ax.plot(x, y, lw=lw, alpha=alpha, color=ROLE_COLOURS.get(g.mission.iloc[0], "tab:gray"))


def _grid_cells(ax, grid, cells, label_stations=True):
    g = grid.g_m / 1e3
    for i, j in cells:
        ax.add_patch(Rectangle(((i - 0.5) * g, (j - 0.5) * g), g, g, fill=True, facecolor="0.97",
                               edgecolor="0.55", lw=0.8, zorder=0))
        ax.plot(i * g, j * g, marker="^", ms=7, color="black", zorder=3)
        if label_stations:
            ax.annotate(f"GS {i},{j}", (i * g, j * g), xytext=(0, -11), textcoords="offset points",
                        ha="center", fontsize=6.5, color="0.25", zorder=3)


def fig1_system(df: pd.DataFrame, grid, t_snap: float | None = None, title: str = ""):
    """The paper's Fig. 1 drawn from ``df`` (the encounter scenario: reports with ``mission``):
    every sub-airspace that heard a UAV with its ground station (GS), each station's link to the
    data processing centre, the UAV tracks, and at ``t_snap`` (default: the middle of the
    scenario) each airborne UAV with its ADS-B OUT broadcast to its cell's station."""
    fig, ax = plt.subplots(figsize=(9.5, 6.8))
    cells = _cells(grid, df)
    _grid_cells(ax, grid, cells)
    _tracks(ax, df, grid, lw=0.8, alpha=0.45)
    g = grid.g_m / 1e3
    ci, cj = np.array(cells).T
    x_right, y_mid = (ci.max() + 0.5) * g, 0.5 * (cj.min() + cj.max()) * g
    dpc = (x_right + 2.0 * g, y_mid)
    w, h = 2.2 * g, 1.5 * g
    ax.add_patch(FancyBboxPatch((dpc[0] - w / 2, dpc[1] - h / 2), w, h, boxstyle="round,pad=0.1",
                                facecolor="#e8eef8", edgecolor="navy", lw=1.4, zorder=4))
    ax.text(*dpc, "data processing centre\n\ntracks (online cleaning)\nprediction of every UAV\n"
            "conflict probe, alerts", ha="center", va="center", fontsize=8, zorder=5)
    bus = x_right + 0.35 * g
    for j in sorted(set(cj.tolist())):      # the stations of a row share one line to the centre
        row = ci[cj == j]
        ax.plot([row.min() * g, bus], [j * g, j * g], color="navy", lw=0.8, alpha=0.35, zorder=1)
        ax.annotate("", (dpc[0] - w / 2 - 0.1 * g, dpc[1] + 0.3 * (j * g - dpc[1]) / max(abs(cj).max() * g, 1)),
                    (bus, j * g), arrowprops=dict(arrowstyle="-|>", color="navy", lw=0.8, alpha=0.6), zorder=1)
    t_snap = float(df.t.median()) if t_snap is None else t_snap
    live = []
    for _, tr in df.groupby("traj_id", sort=True):
        if tr.t.iloc[0] <= t_snap <= tr.t.iloc[-1]:
            live.append((np.interp(t_snap, tr.t, tr.lat), np.interp(t_snap, tr.t, tr.lon), tr.mission.iloc[0]))
    for lat, lon, role in live:
        x, y = _km(grid, lat, lon)
        i, j = np.floor(np.array([x, y]) / g + 0.5)
        ax.plot([x, i * g], [y, j * g], ls=":", lw=1.0, color="0.3", zorder=2)
        ax.plot(x, y, marker="o", ms=6, mec="black", mew=0.6, color=ROLE_COLOURS.get(role, "tab:gray"), zorder=6)
    for role, c in ROLE_COLOURS.items():
        ax.plot([], [], color=c, lw=1.5, label=ROLE_LABELS[role])
    ax.plot([], [], ls="none", marker="o", mec="black", color="white", label=f"UAV at t = {t_snap:.0f} s")
    ax.plot([], [], ls=":", color="0.3", label="ADS-B OUT to its ground station")
    ax.plot([], [], ls="none", marker="^", color="black", label=f"ADS-B IN ground station (sub-airspace {g:g} km)")
    ax.plot([], [], color="navy", alpha=0.5, lw=0.8, label="stations of a row linked to the centre")
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8, frameon=False)
    ax.set(xlabel="east (km)", ylabel="north (km)", aspect="equal",
           title=title or "Fig. 1 — UAV surveillance system based on ADS-B information")
    ax.set_xlim((ci.min() - 0.6) * g, dpc[0] + w / 2 + 0.3 * g)
    ax.set_ylim((cj.min() - 0.6) * g, (cj.max() + 0.6) * g)
    return fig


def _positions(df, idents):
    """hex ident -> (t, lat, lon) arrays of the reports."""
    out = {}
    for tid, g in df.groupby("traj_id", sort=False):
        out[idents[tid]] = (g.t.to_numpy(float), g.lat.to_numpy(float), g.lon.to_numpy(float))
    return out


def alert_map(df: pd.DataFrame, runs: list, truth: pd.DataFrame, grid, title: str = ""):
    """Tracks, the closest approach of every true loss of separation, and each run's ``new`` alerts
    at the midpoint of the pair when raised (filled: matches a true loss; hollow: false alert).
    One panel per run (:class:`.scenario_study.Run`)."""
    n = len(runs)
    fig, axes = plt.subplots(1, n, figsize=(4.6 * n + 0.5, 4.8), squeeze=False, sharex=True, sharey=True)
    pos = _positions(df, hex_idents(df.traj_id.unique()))
    los = truth[truth.los]
    cells = _cells(grid, df)
    for ax, run in zip(axes[0], runs):
        _grid_cells(ax, grid, cells, label_stations=False)
        _tracks(ax, df, grid, lw=0.7, alpha=0.4)
        for _, r in los.iterrows():
            ta, la, lo = pos[r.a_hex]
            x, y = _km(grid, np.interp(r.t_cpa, ta, la), np.interp(r.t_cpa, ta, lo))
            ax.plot(x, y, marker="X", ms=10, color="black", zorder=5)
        al = alerts_frame(run.alerts, truth)
        new = al[al.state == "new"]
        for _, a in new.iterrows():
            xy = [_km(grid, np.interp(a.t_s, pos[h][0], pos[h][1]), np.interp(a.t_s, pos[h][0], pos[h][2]))
                  for h in (a.a, a.b)]
            x, y = np.mean(xy, 0)
            c = "tab:green" if a.true else "tab:purple"
            ax.plot(x, y, marker="*", ms=11, mec=c, mfc=c if a.true else "none", mew=1.2, zorder=6)
        ax.set(title=f"{run.label}, level {run.level:g}: {len(new)} alerts, {int((~new.true).sum())} false",
               xlabel="east (km)", aspect="equal")
        ax.title.set_fontsize(9)
    axes[0, 0].set_ylabel("north (km)")
    handles = [plt.Line2D([], [], ls="none", marker="X", color="black", ms=8, label="true loss of separation (CPA)"),
               plt.Line2D([], [], ls="none", marker="*", color="tab:green", ms=10, label="alert (true)"),
               plt.Line2D([], [], ls="none", marker="*", mec="tab:purple", mfc="none", ms=10, label="false alert")]
    handles += [plt.Line2D([], [], color=c, label=ROLE_LABELS[k]) for k, c in ROLE_COLOURS.items()]
    fig.legend(handles=handles, loc="lower center", ncol=6, fontsize=8, frameon=False, bbox_to_anchor=(0.5, -0.04))
    fig.suptitle(title or "Tracks and alerts", fontsize=11)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return fig


def alert_timeline(runs: list, truth: pd.DataFrame, df: pd.DataFrame | None = None, title: str = ""):
    """One panel per level, one row per pair that lost separation or raised an alert in any run: the
    true loss-of-separation interval (dark band) and closest approach (black bar); in it one line per
    detector from its ``new`` alert (triangle) through its ``update`` records (dots) to ``closed``
    (cross), green when it matches the true loss, purple when false. ``df`` names the pairs by
    trajectory id."""
    names = {} if df is None else {h: t for t, h in hex_idents(df.traj_id.unique()).items()}
    frames = [alerts_frame(r.alerts, truth) for r in runs]
    los = truth[truth.los]
    los_pairs = [tuple(sorted(p)) for p in zip(los.a_hex, los.b_hex)]
    first = {}
    for f in frames:
        for pair, t in f.groupby("pair").t_s.min().items():
            first[pair] = min(t, first.get(pair, np.inf))
    pairs = los_pairs + sorted(set(first) - set(los_pairs), key=first.get)
    levels = sorted({r.level for r in runs})
    dets = list(dict.fromkeys(r.label for r in runs))
    k = len(dets)
    fig, axes = plt.subplots(1, len(levels), figsize=(6.2 * len(levels), 0.2 * len(pairs) * (k + 1) + 1.6),
                             sharex=True, sharey=True, squeeze=False)
    for ax, lvl in zip(axes[0], levels):
        for row, pair in enumerate(pairs):
            y0 = -row * (k + 1)
            if pair in los_pairs:
                r = los.iloc[los_pairs.index(pair)]
                ax.axhspan(y0 - k + 0.5, y0 + 0.5, color="0.93", zorder=0)
                ax.fill_between([r.los_start, r.los_end], y0 - k + 0.5, y0 + 0.5, color="0.45", alpha=0.6, zorder=1)
                ax.plot([r.t_cpa] * 2, [y0 - k + 0.5, y0 + 0.5], color="black", lw=2, zorder=2)
            ax.annotate(" – ".join(names.get(h, h) for h in pair), (0.005, y0 + 0.75),
                        xycoords=("axes fraction", "data"), fontsize=7, fontweight="bold", va="center")
            for q, det in enumerate(dets):
                y = y0 - q
                for run, f in zip(runs, frames):
                    if run.label != det or run.level != lvl:
                        continue
                    for _, life in f[f.pair == pair].sort_values("t_s").groupby("id"):
                        c = "tab:green" if life.true.any() else "tab:purple"
                        ax.plot(life.t_s, [y] * len(life), color=c, lw=1.4, zorder=3)
                        for state, m, ms in (("new", ">", 5), ("update", "o", 2.5), ("closed", "x", 5)):
                            sel = life[life.state == state]
                            ax.plot(sel.t_s, [y] * len(sel), ls="none", marker=m, ms=ms, color=c, zorder=4)
        ax.set_yticks([-row * (k + 1) - q for row in range(len(pairs)) for q in range(k)],
                      [d for _ in pairs for d in dets], fontsize=6.5)
        ax.set_ylim(-len(pairs) * (k + 1) + 0.5, 1.2)
        ax.set(xlabel="scenario time (s)", title=f"level {lvl:g}")
        ax.tick_params(axis="y", length=0)
    handles = [plt.Rectangle((0, 0), 1, 1, color="0.45", alpha=0.6, label="true loss of separation"),
               plt.Line2D([], [], color="black", lw=2, label="closest approach"),
               plt.Line2D([], [], color="tab:green", marker=">", label="alert new > update . closed x (true)"),
               plt.Line2D([], [], color="tab:purple", marker=">", label="false alert")]
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 1.0), ncol=4, fontsize=8, frameon=False)
    fig.suptitle(title or "Alert timeline against the true losses of separation", fontsize=11, y=1.03)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


def scores(table: pd.DataFrame, title: str = ""):
    """False alerts and warning time (least and median, s) per detector and level (bars, one group per
    detector), with the recall over each bar; ``table`` as :func:`.scenario_study.aggregate` returns."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    dets = list(dict.fromkeys(table.detector))
    levels = sorted(table.level.unique())
    width = 0.8 / len(levels)
    for q, lvl in enumerate(levels):
        sub = table[table.level == lvl].set_index("detector").reindex(dets)
        x = np.arange(len(dets)) + (q - (len(levels) - 1) / 2) * width
        c = plt.get_cmap("Blues")(0.45 + 0.45 * q / max(len(levels) - 1, 1))
        axes[0].bar(x, sub.false_alerts, width, color=c, label=f"level {lvl:g}")
        for xi, fa, rc in zip(x, sub.false_alerts, sub.recall):
            axes[0].annotate(f"recall {rc:.0%}", (xi, fa), xytext=(0, 2), textcoords="offset points",
                             ha="center", fontsize=7)
        axes[1].bar(x, sub.warning_s_median, width, color=c, label=f"level {lvl:g} (median)")
        axes[1].plot(x, sub.warning_s_min, ls="none", marker="_", ms=14, mew=2, color="black")
    axes[1].plot([], [], ls="none", marker="_", ms=14, mew=2, color="black", label="least warning")
    axes[1].axhline(15, ls="--", color="tab:red", lw=1, label="target: 15 s")
    for ax, lab in zip(axes, ("false alerts (alert encounters with no loss)", "warning before closest approach (s)")):
        ax.set_xticks(np.arange(len(dets)), dets)
        ax.set_ylabel(lab)
        ax.set_ylim(0, 1.35 * max(ax.get_ylim()[1], 1.0))      # room for the legend above the bars
        ax.legend(fontsize=7, ncol=2, loc="upper left")
    fig.suptitle(title or "Detectors against the truth", fontsize=11)
    fig.tight_layout()
    return fig


def latency(table: pd.DataFrame, interval_s: float = 2.0, title: str = ""):
    """Latency per report (p50 and p99, ms) and the realtime factor against the number of UAVs,
    one line per detector; ``table``: :func:`.scenario_study.measure` rows with a ``detector`` column."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    for q, (det, g) in enumerate(table.groupby("detector", sort=False)):
        c = plt.get_cmap("tab10")(q)
        a.plot(g.uavs, g.latency_p50_ms, "o-", color=c, label=f"{det} p50")
        a.plot(g.uavs, g.latency_p99_ms, "s--", color=c, alpha=0.7, label=f"{det} p99")
        b.plot(g.uavs, g.realtime_factor, "o-", color=c, label=det)
    a.axhline(interval_s * 1e3, ls=":", color="0.4", lw=1, label=f"report interval ({interval_s:g} s)")
    b.axhline(1.0, ls="--", color="tab:red", lw=1, label="keeps up (= 1)")
    a.set(xscale="log", yscale="log", xlabel="UAVs followed", ylabel="latency per report (ms)")
    b.set(xscale="log", yscale="log", xlabel="UAVs followed", ylabel="feed seconds per wall second")
    counts = sorted(table.uavs.unique())
    for ax in (a, b):
        ax.set_xticks(counts, [f"{n:,}" for n in counts])
        ax.xaxis.set_minor_formatter(plt.NullFormatter())
    a.legend(fontsize=7, ncol=2)
    b.legend(fontsize=7)
    fig.suptitle(title or "Latency against the number of UAVs", fontsize=11)
    fig.tight_layout()
    return fig


__all__ = ["alert_map", "alert_timeline", "fig1_system", "latency", "scores"]
