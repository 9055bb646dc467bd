"""Interactive exploration: widgets a chapter opens with one call.

Each widget is a **model** -- plain Python, state -> arrays, equal to what ``evaluate``, the online loop
or ``follow`` computes for the same state, tested without a browser -- and a **view** on the Jupyter widget
stack (ipywidgets controls over a plotly ``FigureWidget``; ``docs/explore.md`` says why). Run headless
(papermill), a widget leaves a still of its initial state, which the HTML report shows as an interactive
plotly figure with its one local copy of plotly.js (:mod:`.display`). The modules are named apart from
the functions (``explorer`` for :func:`trajectory`, ...) so that importing one never hides a function.

* :func:`trajectory` -- a trajectory, a moving window and each motion predictor's next points (:mod:`.explorer`);
* :func:`online` -- the paper's Algorithm 1 step by step, rerun with other settings (:mod:`.stepper`);
* :func:`replay` -- the encounter scenario through the surveillance service, alerts in sync (:mod:`.replayer`);
* :func:`frames` -- one window in the paper's Z-score frame and in the local frame, across the globe
  (:mod:`.globe`);
* :mod:`.figures` -- the report's interactive figures (Fig. 3a in 3D, error along a trajectory, the alert map).
"""
from __future__ import annotations


def trajectory(data, **kw):
    """The trajectory explorer (:func:`.explorer.explore`)."""
    from .explorer import explore

    return explore(data, **kw)


def online(pretrained, points, frame=None, **kw):
    """Algorithm 1 step by step (:func:`.stepper.explore`)."""
    from .stepper import explore

    return explore(pretrained, points, frame, **kw)


def replay(**kw):
    """The surveillance replay (:func:`.replayer.explore`)."""
    from .replayer import explore

    return explore(**kw)


def frames(**kw):
    """Normalisation frames across the globe (:func:`.globe.explore`)."""
    from .globe import explore

    return explore(**kw)


def show(fig):
    """A plotly figure as an interactive figure of the report (:func:`.display.show`)."""
    from .display import show

    return show(fig)
