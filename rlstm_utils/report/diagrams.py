"""Diagrams of the paper drawn with matplotlib (the paper's own figure files are not in its source).

:func:`fig2_structure` -- Fig. 2, "Process of trajectory prediction", as Sec. IV describes it
(data set, removal of short trajectories, normalisation, training and test sets, training and
prediction, error), with its training-prediction step opened up as RLSTM's recurrent loop
(Algorithm 1): pretraining on the training set T, then for each test trajectory, every time a
point t arrives, k Adam iterations on windows from points 1..t and the prediction of t+1, t+2.
"""
from __future__ import annotations

import matplotlib.pyplot as plt
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch


def _box(ax, x, y, w, h, text, face="#eef3fa", edge="#2b4c7e", size=8.5, weight="normal"):
    ax.add_patch(FancyBboxPatch((x - w / 2, y - h / 2), w, h, boxstyle="round,pad=0.02,rounding_size=0.08",
                                facecolor=face, edgecolor=edge, lw=1.2))
    ax.text(x, y, text, ha="center", va="center", fontsize=size, fontweight=weight, wrap=True)


def _arrow(ax, a, b, text="", style="-|>", rad=0.0, colour="#2b4c7e", offset=(0, 0.12), size=7.5):
    ax.add_patch(FancyArrowPatch(a, b, arrowstyle=style, mutation_scale=12, lw=1.2, color=colour,
                                 connectionstyle=f"arc3,rad={rad}", shrinkA=2, shrinkB=2))
    if text:
        ax.text((a[0] + b[0]) / 2 + offset[0], (a[1] + b[1]) / 2 + offset[1], text, ha="center", va="bottom",
                fontsize=size, color=colour)


def fig2_structure(window: int = 15, horizon: int = 2, iters: int = 300, epochs: int = 2, lr: float = 0.01,
                   title: str = "Fig. 2 — process of trajectory prediction, and RLSTM's training-prediction loop"):
    """The paper's Fig. 2 with RLSTM's recurrent training-prediction structure; returns the Figure.

    Top row: the process of Sec. IV. Bottom: Algorithm 1 with the project's settings
    (``window`` input points, ``horizon`` predicted points, ``iters`` = k Adam iterations per
    point, ``epochs`` = e, learning rate ``lr``), and a strip of one trajectory's points at
    step t: those trained on, the last ``window`` fed to the network, and t+1 .. t+horizon.
    """
    first = window + horizon                   # the first step: t = 17 with the paper's settings
    fig, ax = plt.subplots(figsize=(12, 6.0))
    ax.set(xlim=(0, 12), ylim=(0.6, 6.6))
    ax.axis("off")
    # (a) the process of Sec. IV -------------------------------------------------------------
    ax.text(0.1, 6.35, "(a) process of trajectory prediction (Sec. IV)", fontsize=10, fontweight="bold")
    steps = ["UAV trajectory\ndata set", "remove trajectories\nwith too few points",
             "normalise\n(eqs. 13-15)", "split: training set T,\ntest trajectories",
             "train and predict\n(MLP, RNN, LSTM,\nBi-LSTM, RLSTM)", "prediction error\n(eq. 8)"]
    xs = [1.0 + 2.0 * k for k in range(len(steps))]
    for k, (x, s) in enumerate(zip(xs, steps)):
        _box(ax, x, 5.6, 1.7, 0.8, s, face="#fbeee6" if k == 4 else "#eef3fa",
             edge="#b5562b" if k == 4 else "#2b4c7e")
        if k:
            _arrow(ax, (xs[k - 1] + 0.86, 5.6), (x - 0.86, 5.6))
    _arrow(ax, (xs[4], 5.18), (6.0, 4.62), style="-", colour="#b5562b")
    _arrow(ax, (xs[4], 5.18), (11.6, 4.62), style="-", colour="#b5562b")
    # (b) RLSTM, Algorithm 1 -----------------------------------------------------------------
    ax.add_patch(FancyBboxPatch((0.15, 0.75), 11.6, 3.85, boxstyle="round,pad=0.02,rounding_size=0.1",
                                facecolor="none", edgecolor="#b5562b", lw=1.0, ls="--"))
    ax.text(0.3, 4.3, "(b) RLSTM's recurrent training-prediction (Algorithm 1)", fontsize=10, fontweight="bold",
            color="#b5562b")
    _box(ax, 1.35, 2.45, 2.2, 1.7, f"pretraining on T\n\n{epochs} epochs; each training\ntrajectory gets "
         f"k = {iters}\nAdam iterations (lr {lr:g})\non random windows", size=8)
    _arrow(ax, (2.5, 2.45), (3.72, 3.1), "a copy of the\npretrained LSTM\nper test trajectory", offset=(-0.15, -0.75),
           size=7)
    loop = [(4.9, 3.35, f"point t arrives\n(from t = {first})"),
            (8.0, 3.35, f"k = {iters} Adam iterations\non random windows of\n"
                        f"points 1..t ({window} in, {horizon} out)"),
            (8.0, 1.55, f"predict p(t+1) .. p(t+{horizon})\nfrom the last {window} points\n"
                        f"(t-{window - 1} .. t)"),
            (4.9, 1.55, "score when they arrive\n(eq. 8); weights kept\nfor the next step")]
    for x, y, s in loop:
        _box(ax, x, y, 2.3, 1.0, s, size=8)
    _arrow(ax, (6.07, 3.35), (6.83, 3.35))
    _arrow(ax, (8.0, 2.84), (8.0, 2.06))
    _arrow(ax, (6.83, 1.55), (6.07, 1.55))
    _arrow(ax, (4.9, 2.06), (4.9, 2.84), "t = t + 1:\nnext point", offset=(-0.55, -0.2), size=7.5)
    # a strip of one trajectory at step t
    t = first + 2
    x0, dx, n = 9.4, 0.09, t + horizon + 1
    ax.text(x0 + n * dx / 2, 3.95, f"one test trajectory at step t = {t}", ha="center", fontsize=7.5)
    for i in range(1, n + 1):
        if i <= t:
            face = "#2b4c7e" if i > t - window else "#9db4d6"
            ax.plot(x0 + i * dx, 3.6, "o", ms=5, color=face)
        elif i <= t + horizon:
            ax.plot(x0 + i * dx, 3.6, "o", ms=5, mfc="white", mec="#b5562b", mew=1.3)
        else:
            ax.plot(x0 + i * dx, 3.6, "o", ms=4, mfc="white", mec="0.7")
    for i, lab in ((1, "1"), (t, "t"), (t + horizon, f"t+{horizon}")):
        ax.text(x0 + i * dx, 3.42, lab, ha="center", va="top", fontsize=6.5)
    legend = [("#9db4d6", "trained on (1..t)"), ("#2b4c7e", f"and the last {window}: input"),
              ("white", f"t+1 .. t+{horizon}: predicted")]
    for k, (c, s) in enumerate(legend):
        ax.plot(x0 + 0.1, 3.05 - 0.26 * k, "o", ms=5, color=c, mec="#b5562b" if c == "white" else c)
        ax.text(x0 + 0.25, 3.05 - 0.26 * k, s, va="center", fontsize=7.5)
    ax.text(x0 + 0.05, 2.1, "the loop runs until the\ntrajectory's last point;\nall test trajectories\n"
            "(and repeats) step in\nlockstep (chapter 4)", fontsize=7.5, va="top", color="0.3")
    ax.set_title(title, fontsize=11)
    return fig


__all__ = ["fig2_structure"]
