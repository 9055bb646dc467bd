"""Normalisation and frames: one window in the paper's absolute Z-score frame and in the local frame.

The same motion -- a window of reports in East-North-Up metres -- is placed anywhere on the globe
(:func:`place`). The **model** gives, per place, the window in degrees, in the paper's frame (eqs. 13-15,
:class:`rlstm_utils.data.normalise.ZScore`: absolute latitude, longitude and altitude, shifted and scaled
by one training-set mean and std) and in the local frame the motion models and chapter 6's predictor use
(:func:`rlstm_utils.predictors.kinematics.to_local`: metres around the window's last report). In the local
frame the window is the same at Paris, across the antimeridian and at a pole; in the Z-score frame it lands
far from anything the network was trained on, splits at +-180 deg, and spreads in longitude near a pole.
The **view** moves the window with latitude and longitude sliders.
"""
from __future__ import annotations

import numpy as np

from ..core.errors import ConfigError
from ..data import geo
from ..data.normalise import ZScore
from ..predictors import kinematics
from . import arguments

PLACES = {"Paris": (48.8566, 2.3522), "antimeridian (Fiji)": (-16.5, 180.0), "North Pole": (89.9995, 0.0)}


def turning_window(n: int = 15, dt: float = 2.0, speed: float = 12.0, turn_deg: float = 90.0):
    """A UAV flying north and turning east at constant speed: (n, 3) ENU metres and (n,) seconds,
    the last report at the origin."""
    heading = np.radians(np.linspace(0.0, turn_deg, n))
    step = speed * dt * np.stack([np.sin(heading), np.cos(heading), np.full(n, 0.05)], 1)
    enu = np.cumsum(step, 0)
    return enu - enu[-1], np.arange(n) * dt


def place(enu, lat0: float, lon0: float, alt0: float = 100.0) -> np.ndarray:
    """The window ``enu`` (n, 3) with its last report at (lat0, lon0, alt0): (n, 3) lat, lon, alt."""
    lat, lon, alt = geo.enu_to_geodetic(enu[:, 0], enu[:, 1], enu[:, 2], lat0, lon0, alt0)
    return np.stack([lat, (lon + 180.0) % 360.0 - 180.0, alt], -1)


def default_scaler() -> ZScore:
    """A paper-style frame for when a chapter gives none: centred on Paris, the spread of a city's flights."""
    lat, lon = PLACES["Paris"]
    return ZScore((lat, lon, 100.0), (0.05, 0.05, 30.0))


def frames_at(enu, times, lat0: float, lon0: float, scaler: ZScore) -> dict:
    """The window at (lat0, lon0): ``lla``, ``z`` (the paper's frame) and ``local`` (metres, last report at 0)."""
    lla = place(enu, lat0, lon0)
    local, _, _ = kinematics.to_local(lla[None], np.asarray(times, float)[None])
    return dict(lla=lla, z=scaler.transform(lla), local=local[0])


def figure(enu, times, places: dict, scaler: ZScore, height: int = 430):
    """Both frames, one trace per place: left the paper's (lon*, lat*), right the local (east, north) metres."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    fig = make_subplots(rows=1, cols=2, subplot_titles=("paper's frame: Z-scores (lon*, lat*)",
                                                        "local frame: metres around the last report"),
                        horizontal_spacing=0.1)
    colours = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd")
    for (name, (lat, lon)), c in zip(places.items(), colours):
        f = frames_at(enu, times, lat, lon, scaler)
        fig.add_trace(go.Scatter(x=f["z"][:, 1], y=f["z"][:, 0], mode="lines+markers", name=name, legendgroup=name,
                                 line=dict(color=c), marker=dict(size=4)), 1, 1)
        fig.add_trace(go.Scatter(x=f["local"][:, 0], y=f["local"][:, 1], mode="lines+markers", showlegend=False,
                                 legendgroup=name, line=dict(color=c), marker=dict(size=4)), 1, 2)
    fig.update_yaxes(scaleanchor="x2", scaleratio=1, row=1, col=2)
    fig.update_xaxes(title_text="lon* (train-set std units)", row=1, col=1)
    fig.update_xaxes(title_text="east (m)", row=1, col=2)
    fig.update_layout(height=height, template="simple_white", margin=dict(l=50, r=20, t=70, b=40),
                      title="one window, three places: the local frame does not move", legend=dict(orientation="h"))
    return fig


def view(enu, times, scaler: ZScore):
    """Sliders that move a fourth copy of the window over the globe, beside :data:`PLACES`."""
    from .display import Shown, controls, sync

    places = {**PLACES, "your place": PLACES["Paris"]}
    still = figure(enu, times, places, scaler)
    if (found := controls(still)) is None:
        return Shown(None, still)
    w, live = found
    lat = w.FloatSlider(value=places["your place"][0], min=-89.999, max=89.999, step=0.5, description="latitude")
    lon = w.FloatSlider(value=places["your place"][1], min=-180.0, max=180.0, step=0.5, description="longitude")

    def redraw(*_):
        sync(live, figure(enu, times, {**PLACES, "your place": (lat.value, lon.value)}, scaler))

    lat.observe(redraw, names="value")
    lon.observe(redraw, names="value")
    return Shown(w.VBox([w.HBox([lat, lon]), live]), still)


def explore(scaler: ZScore | None = None, window=None):
    """``explore.frames``: ``window`` ((n, 3) ENU metres, (n,) seconds; default a turning UAV) in the frame
    ``scaler`` (chapter 2's; default :func:`default_scaler`) and in the local frame, across the globe."""
    if scaler is not None and not isinstance(scaler, ZScore):
        raise ConfigError(f"scaler must be a ZScore (chapter 2's frame; None: the default), not {scaler!r}")
    if window is not None:
        try:
            enu, times = window
        except (TypeError, ValueError):
            raise ConfigError("window must be (positions (n, 3) in metres, times (n,) in seconds)") from None
    else:
        enu, times = turning_window()
    enu, times = arguments.window(enu, times)
    return view(enu, times, scaler or default_scaler())
