"""What the paper reports, and a check of each claim against our results.

Numbers from Sec. IV of the paper (Figs. 4 and 5): mean 3D error over the 7
test trajectories and 10 repeats. Only these are stated in the text; the
other bars of Fig. 4 are not given as numbers.
"""
from __future__ import annotations

import pandas as pd

from ..predictors import registry
from . import metrics

REPORTED = {"rlstm": 6.25, "rnn": 14.96}     # metres, Fig. 4
BELOW_10M = ("T1", "T3", "T4")               # "RLSTM ... within 10 meters" on these


VERDICTS = ("supported", "not supported", "not testable")


def claims(results: pd.DataFrame, column: str = "j3d_geodesic_m") -> pd.DataFrame:
    """One row per claim of the paper: what it says, what we measured, and a verdict.

    ``results``: the tidy results table restricted to the paper's test set
    (``test_name`` T1..T7). ``verdict`` is one of :data:`VERDICTS`: a claim about the paper's own
    trajectories (its T1, T3, T4 are not ours: the data are not available) is *not testable*;
    ``supported`` (bool) is ``verdict == "supported"``, kept for older readers; ``note`` says why.
    """
    s = metrics.repeat_summary(results, column).set_index("model")["mean"]
    nets = s[s.index.isin(registry.names(family="paper"))].sort_values()
    per_traj = (results[results.model == "rlstm"].groupby(["test_name", "repeat"])[column].mean()
                .groupby("test_name").mean())
    best = s.idxmin()
    r, n = s.get("rlstm", float("nan")), s.get("rnn", float("nan"))
    trend = _trend(results[results.model == "rlstm"], column)
    rows = [
        dict(claim="RLSTM mean 3D error", paper="6.25 m", ours=f"{r:.2f} m",
             verdict=_v(abs(r - 6.25) < 3.0),
             note="on our data, not the paper's (unavailable): a number of the same kind, not the same number"),
        dict(claim="RLSTM is the most accurate network", paper="yes",
             ours=f"best network: {nets.index[0]}", verdict=_v(nets.index[0] == "rlstm"), note=""),
        dict(claim="RNN is the runner-up network, at 14.96 m", paper="RNN, 14.96 m",
             ours=f"{nets.index[1]}, {nets.iloc[1]:.2f} m" if len(nets) > 1 else "-",
             verdict=_v(len(nets) > 1 and nets.index[1] == "rnn"), note=""),
        dict(claim="RNN is \"8.71 m smaller than the results of RLSTM\" (as printed)", paper="RNN < RLSTM by 8.71 m",
             ours=f"RNN - RLSTM = {n - r:.2f} m", verdict="not testable",
             note="the paper contradicts itself: 14.96 - 6.25 = 8.71, so RLSTM is the smaller; "
                  "read as 'RLSTM is 8.71 m below RNN', the row above tests it"),
        dict(claim="RLSTM below 10 m on T1, T3, T4", paper="< 10 m",
             ours=", ".join(f"{t}: {per_traj.get(t, float('nan')):.1f} m" for t in BELOW_10M),
             verdict="not testable",
             note="about the paper's own trajectories; our T1..T7 are other flights with the paper's minimum "
                  "length (> 25 points)"),
        dict(claim="RLSTM's error \"drops to an acceptable range finally\" along a trajectory",
             paper="falls", ours=f"first half {trend[0]:.1f} m, second half {trend[1]:.1f} m",
             verdict=_v(trend[1] < trend[0]),
             note="mean over T1..T7 of each trajectory's first and second half of prediction steps"),
        dict(claim="RLSTM beats every predictor (motion models included; not tested in the paper)",
             paper="(not compared)", ours=f"best overall: {best} ({s[best]:.2f} m)",
             verdict=_v(best == "rlstm"), note="the paper compares networks only"),
    ]
    out = pd.DataFrame(rows)
    out.insert(4, "supported", out.verdict == "supported")
    return out


def _v(ok) -> str:
    return "supported" if bool(ok) else "not supported"


def _trend(rows: pd.DataFrame, column: str) -> tuple:
    """Mean error over the first and the second half of each trajectory's prediction steps."""
    if rows.empty:
        return float("nan"), float("nan")
    g = rows.groupby(["traj_id", "t"])[column].mean().reset_index()
    g["late"] = g.groupby("traj_id").t.rank(pct=True) > 0.5
    h = g.groupby(["traj_id", "late"])[column].mean().unstack()
    return float(h.get(False, pd.Series(dtype=float)).mean()), float(h.get(True, pd.Series(dtype=float)).mean())
