"""Figures of the evidence off the training generator (chapter 8's lead section, ``docs/evidence.md``).

* :func:`intervals` -- each detector's failed and incorrect alerts with their 95 % intervals, one panel per
  test set: where the intervals overlap, the sets do not tell the detectors apart;
* :func:`reliability` -- a reliability diagram: the observed frequency of a loss of separation within 30 s
  against the conflict probability, per detector, on log axes (a calibrated probe lies on the diagonal).
"""
from __future__ import annotations

import matplotlib.pyplot as plt

from ..encounters.pattern_plots import COLOURS

MORE = {"kf-tuned": "tab:olive", "imm-tuned": "tab:pink", "bluesky-cd": "tab:brown", "lookahead-hindcast": "0.3",
        "lookahead-no-survey": "tab:cyan", "lookahead-no-survey-hindcast": "darkslateblue"}


def _colour(det: str) -> str:
    return {**COLOURS, **MORE}.get(det, "0.3")


def intervals(sets: list[dict]):
    """``sets``: :func:`.study.results`' entries. Failed (x) against incorrect alerts (y), each with its interval."""
    n = max(len(sets), 1)
    legend_w = 2.2                                 # inches on the right for the one legend
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n + legend_w, 3.8), squeeze=False)
    for ax, res in zip(axes[0], sets):
        for r in res["points"].itertuples():
            ax.errorbar(r.failed, r.incorrect, xerr=[[r.failed - r.failed_lo], [r.failed_hi - r.failed]],
                        yerr=[[r.incorrect - r.incorrect_lo], [r.incorrect_hi - r.incorrect]], fmt="o",
                        color=_colour(r.detector), capsize=2, label=r.detector)
        losses = int(res["points"].losses.iloc[0])
        ax.set(title=f"{res['label']}\n({losses} losses)", xlabel="failed (missed + late + short)",
               ylabel="incorrect alerts")
        ax.title.set_fontsize(9)
    shown = {}                                     # one legend for every panel's detectors, each named once
    for ax in axes[0]:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            shown.setdefault(label, handle)
    fig.tight_layout(rect=(0, 0, 4.2 * n / (4.2 * n + legend_w), 1))
    fig.legend(list(shown.values()), list(shown), fontsize=7, loc="center right", frameon=False)
    return fig


def reliability(table, title: str = ""):
    """``table``: :func:`.stats.reliability` rows with a ``detector`` column."""
    fig, ax = plt.subplots(figsize=(4.6, 4.2))
    for det, g in table.groupby("detector", sort=False):
        ax.plot(g.p, g.frequency.clip(lower=1e-4), "o-", color=_colour(det), label=det, ms=4)
    ax.plot([1e-3, 1], [1e-3, 1], "k:", lw=1, label="calibrated")
    ax.set(xscale="log", yscale="log", xlim=(8e-4, 1.2), ylim=(8e-4, 1.2), xlabel="conflict probability (bin mean)",
           ylabel="lost separation within 30 s (share)", title=title)
    ax.legend(fontsize=7)
    ax.set_aspect("equal")
    return fig


__all__ = ["intervals", "reliability"]
