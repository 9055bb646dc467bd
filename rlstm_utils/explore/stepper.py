"""Algorithm 1, step by step: the online loop on one trajectory, rerun with other settings.

The **model** (:class:`OnlineModel`) runs :func:`rlstm_utils.learning.online.run` itself -- one copy of
the pretrained LSTM, one trajectory, ``record_before`` and ``record_losses`` on -- so at every step t it
holds the training losses of the k Adam iterations, the prediction of points t+1.. before retraining and
the one after, and their errors in metres. :meth:`OnlineModel.rerun` runs the loop again with another k,
window, learning rate or carry/reset, on the fast path (the native kernels, or PyTorch's hand-written
backward pass where no C compiler is found or ``RLSTM_NATIVE=0``: slower, the same numbers) and records
how long it took (``seconds``). The **view** (:func:`view`) shows the losses at the current point, the
window with both predictions and the truth, and the error before and after retraining along the flight.
"""
from __future__ import annotations

import time

import numpy as np

from ..core.config import OnlineConfig
from ..core.errors import ConfigError
from ..data import geo
from ..data.normalise import HistoryZScore
from ..learning import models, online
from ..learning.training import resolve_backend
from ..studies import metrics
from . import arguments


class OnlineModel:
    """The online loop on one trajectory: ``points`` (n, 3) lat, lon, alt; ``frame`` a normalisation frame
    (:mod:`rlstm_utils.data.normalise`; None: per-trajectory Z-scores of the points so far); ``pretrained`` an LSTM
    ensemble whose copy ``copy`` starts the loop; ``seed`` and ``traj_key`` its random stream, as in
    :func:`rlstm_utils.learning.online.run`."""

    def __init__(self, pretrained: models.Ensemble, points, frame=None, seed: int = 0, traj_key: int = 0,
                 cfg: OnlineConfig = OnlineConfig(), copy: int = 0, backend: str = "auto"):
        self.start = pretrained.select([copy])
        self.points, self.frame = np.asarray(points, float), frame or HistoryZScore()
        self.seed, self.traj_key, self.backend = int(seed), int(traj_key), resolve_backend(backend)
        self.rerun(cfg)

    def windows(self, window: int, horizon: int):
        """The trajectory's windows in the frame (what the chapters hand to the online loop)."""
        return self.frame.windows(self.points, window, horizon)

    def rerun(self, cfg: OnlineConfig) -> OnlineModel:
        """Run the loop with ``cfg``; ``seconds`` is its wall time."""
        self.cfg = cfg
        start = self.start.select([0])
        start.window = cfg.window                                      # an LSTM takes any window length
        self.trajectory = self.windows(cfg.window, cfg.horizon)
        tic = time.perf_counter()
        self.result = online.run(start, [self.trajectory], [self.seed], cfg, record_before=True,
                                 progress=False, backend=self.backend, traj_keys=[self.traj_key],
                                 record_losses=True)
        self.seconds = time.perf_counter() - tic
        key = (0, 0)
        self.after, self.before = self.result.predictions.get(key), self.result.before.get(key)
        self.losses = self.result.losses.get(key) if self.result.losses else None
        self.steps = self.result.steps[:0 if self.after is None else len(self.after)]
        self.after_lla, self.before_lla = self.to_geo(self.after), self.to_geo(self.before)
        self.target = self.points[self.steps[:, None] + np.arange(cfg.horizon)] if len(self.steps) else None
        self.err_after = self.error(self.after_lla)
        self.err_before = self.error(self.before_lla)
        return self

    def to_geo(self, z):
        """Normalised predictions back to lat, lon, alt (the window's own mu, sigma)."""
        if z is None:
            return None
        return self.trajectory.invert(z, self.steps)

    def error(self, lla) -> np.ndarray:
        """Mean 3D error (m) over the predicted points, per step (eq. 4, geodesic)."""
        if lla is None:
            return np.zeros(0)
        return metrics.point_errors(lla, self.target)["j3d_geodesic_m"].mean(1)

    def at(self, k: int) -> dict:
        """Step ``k`` (0-based) as arrays in East-North-Up metres around the trajectory's first report."""
        t, w = int(self.steps[k]), self.cfg.window
        enu = lambda a: np.stack(geo.geodetic_to_enu(a[..., 0], a[..., 1], a[..., 2], *self.points[0]), -1)  # noqa: E731
        return dict(t=t, losses=self.losses[k], window=enu(self.points[t - w:t]), truth=enu(self.target[k]),
                    before=enu(self.before_lla[k]), after=enu(self.after_lla[k]),
                    err_before=float(self.err_before[k]), err_after=float(self.err_after[k]))


def figure(model: OnlineModel, k: int, height: int = 520):
    """The stepper's figure at step ``k``: losses, the window and both predictions, errors along the flight."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    s = model.at(k)
    fig = make_subplots(rows=2, cols=2, specs=[[{}, {"rowspan": 2}], [{}, None]], column_widths=[0.5, 0.5],
                        subplot_titles=(f"training loss at t = {s['t']} (k = {model.cfg.iters})",
                                        "window and next points (East-North, m)",
                                        "3D error before / after retraining (m)"),
                        horizontal_spacing=0.1, vertical_spacing=0.24)
    fig.add_trace(go.Scatter(x=np.arange(1, len(s["losses"]) + 1), y=s["losses"], mode="lines", name="loss",
                             line=dict(color="#d62728")), 1, 1)
    fig.add_trace(go.Scatter(x=model.steps, y=model.err_before, mode="lines+markers", name="before retraining",
                             line=dict(color="gray"), marker=dict(size=3)), 2, 1)
    fig.add_trace(go.Scatter(x=model.steps, y=model.err_after, mode="lines+markers", name="after retraining",
                             line=dict(color="#d62728"), marker=dict(size=3)), 2, 1)
    fig.add_trace(go.Scatter(x=s["window"][:, 0], y=s["window"][:, 1], mode="lines+markers", name="window",
                             line=dict(color="#555555", width=1), marker=dict(size=4)), 1, 2)
    fig.add_trace(go.Scatter(x=s["truth"][:, 0], y=s["truth"][:, 1], mode="markers", name="truth",
                             marker=dict(symbol="star", size=12, color="black")), 1, 2)
    for key, colour in (("before", "gray"), ("after", "#d62728")):
        fig.add_trace(go.Scatter(x=s[key][:, 0], y=s[key][:, 1], mode="markers", showlegend=False,
                                 marker=dict(size=9, color=colour,
                                             symbol="circle-open" if key == "before" else "circle")), 1, 2)
    fig.add_vline(x=s["t"], line=dict(color="black", width=1, dash="dash"), row=2, col=1)
    fig.update_yaxes(type="log", row=1, col=1)
    fig.update_yaxes(scaleanchor="x2", scaleratio=1, row=1, col=2)
    fig.update_xaxes(title_text="Adam iteration", row=1, col=1)
    fig.update_xaxes(title_text="step t", row=2, col=1)
    mode = "carry" if model.cfg.carry else "reset"
    fig.update_layout(height=height, template="simple_white", margin=dict(l=50, r=20, t=80, b=40),
                      legend=dict(orientation="h", y=-0.14),
                      title=(f"t = {s['t']}: error {s['err_before']:.1f} m before, {s['err_after']:.1f} m after "
                             f"retraining ({mode}, lr {model.cfg.lr:g}; rerun {model.seconds:.2f} s, "
                             f"{model.backend})"))
    return fig


def view(model: OnlineModel, k: int = 0):
    """The stepper as a :class:`~.display.Shown`: a step slider and play button; k, window, learning rate
    and carry/reset rerun the loop."""
    from .display import Shown, controls, player, sync

    still = figure(model, k)
    if (found := controls(still)) is None:
        return Shown(None, still, model)
    w, live = found
    cfg = model.cfg
    step, play = player(w, len(model.steps), k, "step", 500)
    iters = w.IntSlider(value=cfg.iters, min=1, max=max(300, cfg.iters), description="k")
    window = w.IntSlider(value=cfg.window, min=3, max=30, description="window")
    lr = w.FloatLogSlider(value=cfg.lr, base=10, min=-4, max=-1, description="learning rate")
    carry = w.ToggleButtons(options=[("carry", True), ("reset", False)], value=cfg.carry)
    note = w.HTML(_note(model))

    def redraw(*_):
        sync(live, figure(model, step.value))
        live.layout.title = figure(model, step.value).layout.title

    def rerun(*_):
        model.rerun(OnlineConfig(**{**model.cfg.to_dict(), "iters": iters.value, "window": window.value,
                                    "lr": lr.value, "carry": carry.value}))
        step.max = play.max = max(0, len(model.steps) - 1)
        step.value = min(step.value, step.max)
        note.value = _note(model)
        redraw()

    step.observe(redraw, names="value")
    for control in (iters, window, lr, carry):
        control.observe(rerun, names="value")
    box = w.VBox([w.HBox([play, step]), w.HBox([iters, window, lr, carry]), note, live])
    return Shown(box, still, model)


def _note(model: OnlineModel) -> str:
    slow = "" if model.backend == "native" else (" (the PyTorch path: no C compiler here, or RLSTM_NATIVE=0; "
                                                  "tens of times slower than the native kernels)")
    return (f"rerun of {len(model.steps)} steps x k = {model.cfg.iters}: {model.seconds:.2f} s on the "
            f"{model.backend} path{slow}")


def explore(pretrained, points, frame=None, seed: int = 0, traj_key: int = 0, cfg: OnlineConfig | None = None,
            step: int = 0, backend: str = "auto"):
    """``explore.online``: Algorithm 1 on one trajectory (``points`` (n, 3) lat, lon, alt, or a DataFrame
    with those columns), starting from copy 0 of ``pretrained`` with ``cfg`` (default: the paper's)."""
    if pretrained is None:
        raise ConfigError("pretrained must be the pretrained network (chapter 4's ensemble), not None")
    if hasattr(points, "columns"):
        missing = [c for c in ("lat", "lon", "alt") if c not in points.columns]
        if missing:
            raise ConfigError(f"points needs the columns lat, lon, alt; missing: {', '.join(missing)}")
        points = points[["lat", "lon", "alt"]].to_numpy(float)
    try:
        points = np.asarray(points, float)
    except (TypeError, ValueError):
        raise ConfigError(f"points must be (n, 3) latitude, longitude, altitude, not {type(points).__name__}") from None
    if points.ndim != 2 or points.shape[1] != 3:
        raise ConfigError(f"points must be (n, 3) latitude, longitude, altitude, not shape {points.shape}")
    seed, traj_key = arguments.integer("seed", seed), arguments.integer("traj_key", traj_key)
    step = arguments.integer("step", step)
    model = OnlineModel(pretrained, points, frame, seed, traj_key, cfg or OnlineConfig(), backend=backend)
    if not len(model.steps):
        raise ConfigError(f"the trajectory has {len(points)} points; the online loop needs "
                          f"{model.cfg.window + model.cfg.horizon + 1}")
    if step >= len(model.steps):
        raise ConfigError(f"step must be an integer from 0 to {len(model.steps) - 1}, not {step}")
    return view(model, step)
