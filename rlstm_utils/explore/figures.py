"""The report's interactive figures: plotly versions of figures a reader wants to turn and zoom.

* :func:`fig3` -- Fig. 3 in one figure: the trajectory and its predictions in 3D (East-North-Up metres,
  Fig. 3a) beside the error along the trajectory (Fig. 3b);
* the surveillance map with its alert timeline is the still of :func:`rlstm_utils.explore.replay`.

Each returns a plotly figure; :func:`rlstm_utils.explore.display.show` displays it so that the HTML report
keeps it interactive, with no kernel and no network.
"""
from __future__ import annotations

import numpy as np

from ..data import geo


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
