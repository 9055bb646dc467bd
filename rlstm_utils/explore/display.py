"""How a widget shows itself: live controls in a kernel with a frontend, a still everywhere else.

A widget's :class:`Shown` carries two views of one state in one display: the ipywidgets box (what
JupyterLab, Notebook and VS Code render) and a **still** of the initial state -- the plotly figure as a
``<div>`` whose script draws it with ``window.Plotly`` -- that papermill keeps in the executed notebook
and nbconvert puts in the HTML report (:func:`rlstm_utils.report.build._convert` adds the one local copy
of plotly.js the page needs and drops the widget view, whose state would be fetched from a CDN). A
frontend with widgets prefers the widget view; one without (nbconvert, a headless run) takes the still.
Nothing here fetches anything from the network.
"""
from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
PLOT_CLASS = "plotly-graph-div"      # what plotly calls the div it draws into; the report looks for it
CONFIG = {"displaylogo": False, "responsive": True}


def plotly_js() -> Path:
    """The plotly.js that comes with the plotly package (one local file; the report copies it)."""
    import plotly

    return Path(plotly.__file__).with_name("package_data") / "plotly.min.js"


def still_html(fig) -> str:
    """``fig`` (a plotly figure) as a ``<div>`` and a script that draws it with ``window.Plotly``; the
    div's id follows from the figure, so the same state gives the same bytes."""
    import plotly.io as pio

    spec = fig.to_plotly_json()
    digest = hashlib.sha1(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()[:12]
    return pio.to_html(fig, include_plotlyjs=False, full_html=False, config=CONFIG,
                       div_id=f"rlstm-{digest}", default_height=f"{fig.layout.height or 480}px")


def figure_widget(fig):
    """``fig`` as a live plotly ``FigureWidget``, or None where the widget stack is missing (then only
    the still is shown)."""
    # the widget imports nbformat, whose jsonschema builds rfc3987_syntax's grammar (~2 s) for "iri" formats
    # no notebook uses; marked missing, jsonschema skips it (as rlstm_utils.report.build._quiet_imports does)
    sys.modules.setdefault("rfc3987_syntax", None)
    try:
        import plotly.graph_objects as go

        return go.FigureWidget(fig)
    except ImportError:
        return None


def controls(still):
    """``(ipywidgets, the live FigureWidget of still)``, or None where the widget stack is missing (the view
    then shows only the still)."""
    try:
        import ipywidgets as w
    except ImportError:
        return None
    live = figure_widget(still)
    return None if live is None else (w, live)


def player(w, n: int, value: int, description: str, interval: int):
    """A slider over ``0 .. n - 1`` and a play button that moves it in the browser (``jslink``)."""
    slider = w.IntSlider(value=value, min=0, max=n - 1, description=description)
    play = w.Play(value=value, min=0, max=n - 1, interval=interval)
    w.jslink((play, "value"), (slider, "value"))
    return slider, play


def sync(widget, fig) -> None:
    """Copy the traces' coordinates and the layout's title and shapes of ``fig`` into ``widget`` (same
    traces, in the same order: a view builds one figure per state and shows it this way)."""
    with widget.batch_update():
        for live, new in zip(widget.data, fig.data):
            for key in ("x", "y", "z", "text"):
                if key in new:
                    live[key] = new[key]
        widget.layout.title = fig.layout.title
        widget.layout.shapes = fig.layout.shapes
        widget.layout.annotations = fig.layout.annotations


class Shown:
    """A widget's box and its still in one display (see the module docstring). ``box`` may be None
    (no ipywidgets): only the still. ``model`` and ``figure`` stay reachable for a reader's own code."""

    def __init__(self, box, still_figure, model=None):
        self.box, self.figure, self.model = box, still_figure, model

    def _repr_mimebundle_(self, include=None, exclude=None):
        what = type(self.model).__name__ if self.model is not None else "figure"
        bundle = {"text/html": still_html(self.figure), "text/plain": f"{what} (interactive; a still here)"}
        if self.box is not None:
            data = self.box._repr_mimebundle_()
            data = data[0] if isinstance(data, tuple) else data
            if WIDGET_VIEW in (data or {}):
                bundle[WIDGET_VIEW] = data[WIDGET_VIEW]
        return bundle


def show(fig) -> Shown:
    """A plotly figure alone as an interactive figure of the report (no controls)."""
    return Shown(None, fig)
