"""The report's interactive figures: plotly versions of figures a reader wants to turn and zoom.

* :func:`fig3` -- Fig. 3 in one figure: the trajectory and its predictions in 3D (East-North-Up metres,
  Fig. 3a) beside the error along the trajectory (Fig. 3b);
* :func:`error_along` -- each predictor's mean error against the prediction step along the trajectory;
* :func:`alerts` -- the surveillance map with the alerts where they were raised, beside the alert
  timeline against the true losses of separation (chapter 7's ``follow`` runs); the same batch by batch
  is the still of :func:`rlstm_utils.explore.replay`.

Each returns a plotly figure; :func:`rlstm_utils.explore.display.show` displays it so that the HTML report
keeps it interactive, with no kernel and no network.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from ..data import geo
from ..predictors import registry


def fig3(truth_lla, pred_lla, steps, per_step=None, title: str = "", height: int = 520):
    """``truth_lla`` (n, 3) the trajectory, ``pred_lla`` (N, horizon, 3) the predictions made at the 1-based
    ``steps`` (N,), ``per_step`` a table with ``t`` and ``mean`` (and ``min``, ``max``) error in metres."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    truth, pred = np.asarray(truth_lla, float), np.asarray(pred_lla, float)
    e, n, u = geo.geodetic_to_enu(truth[:, 0], truth[:, 1], truth[:, 2], *truth[0])
    pe, pn, pu = geo.geodetic_to_enu(pred[..., 0], pred[..., 1], pred[..., 2], *truth[0])
    cols = 2 if per_step is not None else 1
    titles = ("trajectory and predictions (ENU, m)", "3D error along the trajectory (m)")[:cols]
    fig = make_subplots(rows=1, cols=cols, specs=[[{"type": "scene"}] + ([{}] if cols == 2 else [])],
                        column_widths=[0.6, 0.4] if cols == 2 else None, subplot_titles=titles)
    fig.add_trace(go.Scatter3d(x=e, y=n, z=u, mode="lines+markers", name="truth", line=dict(color="black", width=3),
                               marker=dict(size=2, color="black")), 1, 1)
    gap = lambda a: np.c_[a, np.full(len(a), np.nan)].ravel()      # noqa: E731  one line per prediction
    first = np.asarray(steps) - 1                                   # the point each prediction starts from
    fig.add_trace(go.Scatter3d(x=gap(np.c_[e[first], pe]), y=gap(np.c_[n[first], pn]), z=gap(np.c_[u[first], pu]),
                               mode="lines", name="predicted t+1, t+2", line=dict(color="#d62728", width=2)), 1, 1)
    fig.add_trace(go.Scatter3d(x=pe.ravel(), y=pn.ravel(), z=pu.ravel(), mode="markers", showlegend=False,
                               marker=dict(size=2.5, color="#d62728")), 1, 1)
    if per_step is not None:
        if {"min", "max"} <= set(per_step):
            fig.add_trace(go.Scatter(x=np.r_[per_step.t, per_step.t[::-1]], y=np.r_[per_step["max"],
                                     per_step["min"][::-1]], fill="toself", mode="none", name="range over repeats",
                                     fillcolor="rgba(214,39,40,0.2)"), 1, 2)
        fig.add_trace(go.Scatter(x=per_step.t, y=per_step["mean"], mode="lines", name="mean over repeats",
                                 line=dict(color="#d62728")), 1, 2)
        fig.update_xaxes(title_text="step t", row=1, col=2)
    fig.update_scenes(xaxis_title="east (m)", yaxis_title="north (m)", zaxis_title="up (m)", aspectmode="data")
    fig.update_layout(height=height, template="simple_white", title=title, margin=dict(l=10, r=10, t=70, b=30),
                      legend=dict(orientation="h"))
    return fig


def error_along(curve: pd.DataFrame, count: pd.Series | None = None, title: str = "", height: int = 420):
    """``curve``: mean 3D error (m) by prediction step along the trajectory (index) and predictor (columns);
    ``count`` the trajectories reaching each step (in the hover text)."""
    import plotly.graph_objects as go

    fig = go.Figure()
    n = None if count is None else count.reindex(curve.index)
    for m in registry.ordered(curve.columns):
        fig.add_trace(go.Scatter(x=curve.index, y=curve[m], mode="lines", name=registry.label(m),
                                 line=dict(color=registry.colour(m)),
                                 customdata=None if n is None else n.to_numpy(),
                                 hovertemplate="step %{x}: %{y:.1f} m" + ("" if n is None else
                                                                          " (%{customdata} trajectories)")))
    fig.update_yaxes(type="log", title_text="mean 3D error (m)")
    fig.update_xaxes(title_text="prediction step along the trajectory (t - 16)")
    fig.update_layout(height=height, template="simple_white", title=title, margin=dict(l=60, r=20, t=60, b=40))
    return fig


def alerts(df: pd.DataFrame, runs, truth: pd.DataFrame, grid, title: str = "", height: int = 560):
    """The map (km on ``grid``'s plane): tracks, the closest approach of every true loss of separation
    and each run's ``new`` alerts at the pair's midpoint (filled: a true loss; hollow: a false alert);
    beside it the timeline, one row per pair: the true loss (grey) and each run's alert lives. ``runs``:
    :class:`rlstm_utils.encounters.scenario_study.Run` of one scenario ``df`` with its ``truth``."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    from ..encounters.scenario_study import alerts_frame
    from ..feeds.sbs import hex_idents

    hexes = hex_idents(df.traj_id.unique())
    km = lambda lat, lon: np.array(grid.xy(lat, lon)) / 1e3          # noqa: E731
    pos = {hexes[t]: (g.t.to_numpy(float), g.lat.to_numpy(float), g.lon.to_numpy(float))
           for t, g in df.groupby("traj_id", sort=False)}
    at = lambda h, t: km(np.interp(t, pos[h][0], pos[h][1]), np.interp(t, pos[h][0], pos[h][2]))   # noqa: E731
    fig = make_subplots(rows=1, cols=2, column_widths=[0.5, 0.5], horizontal_spacing=0.1,
                        subplot_titles=("tracks and alerts (km)", "alerts against the true losses of separation"))
    xs, ys = [], []
    for g in pos.values():
        x, y = km(g[1], g[2])
        xs += [*x, np.nan]
        ys += [*y, np.nan]
    fig.add_trace(go.Scatter(x=xs, y=ys, mode="lines", name="tracks", line=dict(color="#cccccc", width=1)), 1, 1)
    los = truth[truth.los]
    cpa = np.array([at(a, t) for a, t in zip(los.a_hex, los.t_cpa)]).reshape(-1, 2)
    fig.add_trace(go.Scatter(x=cpa[:, 0], y=cpa[:, 1], mode="markers", name="true loss of separation (CPA)",
                             marker=dict(symbol="x", size=11, color="black")), 1, 1)
    frames = [alerts_frame(r.alerts, truth) for r in runs]
    pairs = [tuple(sorted(p)) for p in zip(los.a_hex, los.b_hex)]
    pairs += sorted({p for f in frames for p in f.pair} - set(pairs), key=str)
    row = {p: i for i, p in enumerate(pairs)}
    for k, (run, f) in enumerate(zip(runs, frames)):
        colour = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2"][k % 6]
        name = f"{run.label} @ {run.level:g}"
        new = f[f.state == "new"]
        mid = np.array([(at(a, t) + at(b, t)) / 2 for a, b, t in zip(new.a, new.b, new.t_s)]).reshape(-1, 2)
        fig.add_trace(go.Scatter(x=mid[:, 0], y=mid[:, 1], mode="markers", name=name, legendgroup=name,
                                 text=[f"{'-'.join(p)} at {t:.0f} s ({'true' if ok else 'false'})"
                                       for p, t, ok in zip(new.pair, new.t_s, new.true)],
                                 marker=dict(symbol=np.where(new.true, "star", "star-open").tolist(), size=11,
                                             color=colour)), 1, 1)
        lx, ly = [], []
        offset = (k + 1) / (len(runs) + 1) - 0.5
        for _, life in f.sort_values("t_s").groupby("id"):
            lx += [*life.t_s, np.nan]
            ly += [row[life.pair.iloc[0]] + offset] * len(life) + [np.nan]
        fig.add_trace(go.Scatter(x=lx, y=ly, mode="lines+markers", showlegend=False, legendgroup=name,
                                 line=dict(color=colour, width=2), marker=dict(size=3), hoverinfo="x+name",
                                 name=name), 1, 2)
    for r, p in zip(los.itertuples(), pairs):
        fig.add_shape(type="rect", x0=r.los_start, x1=r.los_end, y0=row[p] - 0.5, y1=row[p] + 0.5,
                      fillcolor="rgba(0,0,0,0.25)", line=dict(width=0), row=1, col=2)
    fig.update_yaxes(scaleanchor="x", scaleratio=1, title_text="north (km)", row=1, col=1)
    fig.update_xaxes(title_text="east (km)", row=1, col=1)
    fig.update_yaxes(tickvals=list(row.values()), ticktext=["-".join(p) for p in pairs], autorange="reversed",
                     row=1, col=2)
    fig.update_xaxes(title_text="feed time (s)", row=1, col=2)
    fig.update_layout(height=height, template="simple_white", title=title, margin=dict(l=50, r=20, t=70, b=40),
                      legend=dict(orientation="h", y=-0.12))
    return fig
