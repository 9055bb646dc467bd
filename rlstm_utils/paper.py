"""What the paper reports, and a check of each claim against our results.

Numbers from Sec. IV of the paper (Figs. 4 and 5): mean 3D error over the 7
test trajectories and 10 repeats. Only these are stated in the text; the
other bars of Fig. 4 are not given as numbers.
"""
from __future__ import annotations

import pandas as pd

from . import metrics
from .predictors import registry

REPORTED = {"rlstm": 6.25, "rnn": 14.96}     # metres, Fig. 4
BELOW_10M = ("T1", "T3", "T4")               # "RLSTM ... within 10 meters" on these


def claims(results: pd.DataFrame, column: str = "j3d_geodesic_m") -> pd.DataFrame:
    """One row per claim of the paper: what it says, what we measured, supported or not.

    ``results``: the tidy results table restricted to the paper's test set
    (``test_name`` T1..T7).
    """
    s = metrics.repeat_summary(results, column).set_index("model")["mean"]
    nets = s[s.index.isin(registry.names(family="paper"))].sort_values()
    per_traj = (results[results.model == "rlstm"].groupby(["test_name", "repeat"])[column].mean()
                .groupby("test_name").mean())
    best = s.idxmin()
    rows = [
        dict(claim="RLSTM mean 3D error", paper="6.25 m", ours=f"{s.get('rlstm', float('nan')):.2f} m",
             supported=bool(abs(s.get("rlstm", 1e9) - 6.25) < 3.0)),
        dict(claim="RLSTM is the most accurate network", paper="yes",
             ours=f"best network: {nets.index[0]}", supported=bool(nets.index[0] == "rlstm")),
        dict(claim="RNN is the runner-up network, at 14.96 m", paper="RNN, 14.96 m",
             ours=f"{nets.index[1]}, {nets.iloc[1]:.2f} m" if len(nets) > 1 else "-",
             supported=bool(len(nets) > 1 and nets.index[1] == "rnn")),
        dict(claim="RLSTM below 10 m on T1, T3, T4", paper="< 10 m",
             ours=", ".join(f"{t}: {per_traj.get(t, float('nan')):.1f} m" for t in BELOW_10M),
             supported=bool(all(per_traj.get(t, 1e9) < 10 for t in BELOW_10M))),
        dict(claim="RLSTM beats every predictor (motion models included; not tested in the paper)",
             paper="(not compared)", ours=f"best overall: {best} ({s[best]:.2f} m)",
             supported=bool(best == "rlstm")),
    ]
    return pd.DataFrame(rows)
