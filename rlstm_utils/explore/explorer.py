"""The trajectory explorer: one trajectory, a moving window, each motion predictor's next points.

The **model** (:class:`TrajectoryModel`) is plain Python: the trajectory's evaluation windows as
``evaluate`` makes them (:func:`rlstm_utils.data.windows.make_windows`, ``partial=True`` like a user's
file), every chosen predictor's predictions of all of them at once (``predictor.predict``), and their
errors by :func:`rlstm_utils.studies.evaluate.score` -- so what the slider shows at step t is exactly
row t of what ``evaluate`` computes. :meth:`TrajectoryModel.at` turns one step into arrays in East-North-Up
metres around the trajectory's first report. The **view** (:func:`view`) is a map, an altitude profile
and the error along the trajectory, with a picker, predictor toggles, a time slider and a play button;
the reports cleaning dropped (the cleaning log's ``t``, ``lat``, ``lon``, ``alt``) are crosses where they were.

The motion predictors (CV, CA, Kalman, IMM) work from a fresh clone: with their default settings, the
settings a chapter fitted (``physics=store.models / "physics.json"``) or fitted on ``train``. Any other
fitted predictor (chapter 6's residual networks and mixture) is passed as itself.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..core.errors import ConfigError
from ..data import cleaning, geo, sources
from ..data.windows import make_windows
from ..predictors import MotionPredictor, baselines, registry
from ..studies import evaluate
from . import arguments

MOTION = ("cv", "ca", "kf", "imm")


HIDDEN_DROPS = ("thin",)     # every n-th report is kept by design, not for a fault: ``drop_rules`` shows them


def load(data):
    """Trajectories in the tidy schema and their cleaning log: a DataFrame as it is (no log), or a user's
    file read and cleaned the way ``evaluate`` reads it (:func:`rlstm_utils.data.sources.read_csv`, then the
    cleaning rules, 18 points at least)."""
    if isinstance(data, pd.DataFrame):
        return data, None
    raw = sources.read_csv(Path(data))
    clean, clog = cleaning.clean(raw, cleaning.CleaningConfig(min_points=18))
    return clean, clog.table


def assign_drops(df: pd.DataFrame, log: pd.DataFrame | None, rules=None,
                 near_s: float = cleaning.CleaningConfig.max_gap_s) -> dict:
    """The dropped reports of a cleaning ``log`` (:attr:`rlstm_utils.data.cleaning.CleaningLog.table`, or
    ``cleaning_log.csv``) by cleaned trajectory of ``df``: a report joins the trajectory of its flight (the
    id the rule saw, before any split: readers make it the flight id) nearest to it in time, 0 inside its
    span, if within ``near_s`` of it (a run of reports far from every kept one, say on the ground an hour
    earlier, joins none). ``rules``: which rules (default all but ``HIDDEN_DROPS``); reports with no valid
    position are left out."""
    if log is None or not len(log) or "lat" not in log:
        return {}
    keep = log.rule.isin(rules) if rules is not None else ~log.rule.isin(HIDDEN_DROPS)
    log = log[keep & np.isfinite(log[["t", "lat", "lon", "alt"]].to_numpy(float)).all(1)
              & (log.lat.abs() <= 90) & (log.lon.abs() <= 180)]
    spans = df.groupby("traj_id", sort=False).agg(flight=("flight_id", "first"), t0=("t", "min"), t1=("t", "max"))
    out = {}
    for flight, d in log.groupby(log.traj_id.astype(str).str.split("#").str[0], sort=False):
        s = spans[spans.flight == flight]
        if s.empty:
            continue
        t = d.t.to_numpy(float)[:, None]
        apart = np.maximum(s.t0.to_numpy() - t, t - s.t1.to_numpy()).clip(0)
        near = apart.min(1) <= near_s
        for tid, g in d[near].groupby(s.index.to_numpy()[apart.argmin(1)][near], sort=False):
            out[tid] = g.reset_index(drop=True)
    return out


def predictors_for(names, horizon: int = 2, physics=None, train: pd.DataFrame | None = None) -> list:
    """Motion predictors by name: settings from ``physics`` (a ``physics.json`` or {name: fitted model}),
    fitted on ``train``'s windows, or the defaults. An item that is not a name is a fitted predictor
    (``name``, ``predict``) and is used as it is."""
    for n in names:
        if isinstance(n, str) and n not in baselines.PHYSICS:
            raise ConfigError(f"the explorer runs the motion predictors {', '.join(baselines.PHYSICS)} by name, "
                              f"not {n!r} (pass a fitted predictor itself)")
    named = [n for n in names if isinstance(n, str)]
    if physics is not None and not isinstance(physics, dict):
        physics = baselines.load(physics, named)
    out = []
    for n in names:
        if not isinstance(n, str):
            out.append(n)
            continue
        p = MotionPredictor(physics[n]) if physics and n in physics else MotionPredictor.named(n, horizon)
        if train is not None and not (physics and n in physics):
            p.fit(make_windows(train, 15, horizon))
        out.append(p)
    return out


class TrajectoryModel:
    """State -> arrays for one trajectory of ``df`` (see the module docstring)."""

    def __init__(self, df: pd.DataFrame, predictors, window: int = 15, horizon: int = 2,
                 formulation: str = "next", drops: pd.DataFrame | None = None, drop_rules=None, traj_id=None):
        self.df, self.window, self.horizon, self.formulation = df, window, horizon, formulation
        self.predictors = list(predictors)
        self.all_drops = assign_drops(df, drops, drop_rules)
        sizes = df.groupby("traj_id", sort=False).size()
        self.ids = [t for t, n in sizes.items() if n >= window + horizon + 1]
        if not self.ids:
            raise ConfigError(f"no trajectory has the {window + horizon + 1} points a prediction needs")
        if traj_id is not None and traj_id not in self.ids:
            raise ConfigError(f"no trajectory {traj_id!r} with enough points; some are {self.ids[:5]}")
        self.select(self.ids[0] if traj_id is None else traj_id)

    def select(self, traj_id) -> TrajectoryModel:
        """Make ``traj_id`` the current trajectory: its windows, predictions and errors."""
        g = self.df[self.df.traj_id == traj_id]
        self.traj_id = traj_id
        self.win = make_windows(g, self.window, self.horizon, partial=True)
        self.points = self.win.points[traj_id]                        # (n, 4) lat, lon, alt, t
        self.origin = self.points[0, :3]
        self.enu = self.to_enu(self.points[:, :3])
        self.pred = {p.name: p.predict(self.win, self.formulation)[0] for p in self.predictors}
        self.scores = {n: evaluate.score(y, self.win, n, 0) for n, y in self.pred.items()}
        none = pd.DataFrame(columns=["rule", "t", "lat", "lon", "alt"])
        self.drops = self.all_drops.get(traj_id, none)                  # its dropped reports, by rule and time
        self.drops_enu = self.to_enu(self.drops[["lat", "lon", "alt"]].to_numpy(float).reshape(-1, 3))
        return self

    @property
    def steps(self) -> np.ndarray:
        """The 1-based steps t with a prediction (the slider's values)."""
        return self.win.t

    def to_enu(self, lla) -> np.ndarray:
        lla = np.asarray(lla, float)
        e, n, u = geo.geodetic_to_enu(lla[..., 0], lla[..., 1], lla[..., 2], *self.origin)
        return np.stack([e, n, u], -1)

    def errors(self, name: str) -> pd.Series:
        """Mean 3D error (m) of ``name`` over the predicted steps, by t: the curve beside the map."""
        s = self.scores[name]
        return s.groupby("t").j3d_geodesic_m.mean()

    def at(self, k: int) -> dict:
        """Row ``k`` (0-based) as arrays: ``t``, ``time`` (s), the window, the truth of the next points and
        each predictor's prediction, in ENU metres (``*_lla`` in degrees and metres)."""
        t = int(self.win.t[k])
        truth = self.win.Y[k]
        known = np.isfinite(truth).all(-1)
        return dict(t=t, time=float(self.points[t - 1, 3]), window=self.to_enu(self.win.X[k]),
                    window_time=self.win.T[k], truth=self.to_enu(truth[known]), truth_lla=truth[known],
                    truth_time=self.points[t:t + known.sum(), 3],
                    pred={n: self.to_enu(y[k]) for n, y in self.pred.items()},
                    pred_lla={n: y[k] for n, y in self.pred.items()})


def figure(model: TrajectoryModel, k: int, height: int = 520):
    """The explorer's figure at row ``k``: map (ENU), altitude profile and error along the trajectory."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    s = model.at(k)
    fig = make_subplots(rows=2, cols=2, column_widths=[0.55, 0.45], specs=[[{"rowspan": 2}, {}], [None, {}]],
                        subplot_titles=("map (East-North, m)", "altitude (m)", "3D error along the trajectory (m)"),
                        horizontal_spacing=0.09, vertical_spacing=0.14)
    tt = model.points[:, 3]
    fig.add_trace(go.Scatter(x=model.enu[:, 0], y=model.enu[:, 1], mode="lines", name="track",
                             line=dict(color="#bbbbbb", width=1.5)), 1, 1)
    fig.add_trace(go.Scatter(x=tt, y=model.points[:, 2], mode="lines", showlegend=False,
                             line=dict(color="#bbbbbb", width=1.5)), 1, 2)
    fig.add_trace(go.Scatter(x=s["window"][:, 0], y=s["window"][:, 1], mode="lines+markers", name="window",
                             line=dict(color="#555555", width=1), marker=dict(size=4)), 1, 1)
    fig.add_trace(go.Scatter(x=s["window_time"], y=model.win.X[k][:, 2], mode="lines+markers", showlegend=False,
                             line=dict(color="#555555", width=1), marker=dict(size=4)), 1, 2)
    fig.add_trace(go.Scatter(x=s["truth"][:, 0], y=s["truth"][:, 1], mode="markers", name="truth",
                             marker=dict(symbol="star", size=12, color="black")), 1, 1)
    fig.add_trace(go.Scatter(x=s["truth_time"], y=s["truth_lla"][:, 2], mode="markers", showlegend=False,
                             marker=dict(symbol="star", size=12, color="black")), 1, 2)
    dt = np.diff(s["window_time"]).mean()
    for name, p in s["pred"].items():
        c = registry.colour(name)
        fig.add_trace(go.Scatter(x=np.r_[s["window"][-1, 0], p[:, 0]], y=np.r_[s["window"][-1, 1], p[:, 1]],
                                 mode="lines+markers", name=registry.label(name), legendgroup=name,
                                 line=dict(color=c, dash="dot"), marker=dict(size=7, color=c)), 1, 1)
        fig.add_trace(go.Scatter(x=s["time"] + dt * np.arange(1, len(p) + 1), y=s["pred_lla"][name][:, 2],
                                 mode="markers", showlegend=False, legendgroup=name,
                                 marker=dict(size=7, color=c)), 1, 2)
        err = model.errors(name)
        fig.add_trace(go.Scatter(x=model.points[err.index.to_numpy() - 1, 3], y=err.to_numpy(), mode="lines",
                                 showlegend=False, legendgroup=name, line=dict(color=c)), 2, 2)
    text = [f"{r} at {t:.1f} s" for r, t in zip(model.drops.rule, model.drops.t)]
    mark = dict(symbol="x", size=8, color="#9467bd")
    fig.add_trace(go.Scatter(x=model.drops_enu[:, 0], y=model.drops_enu[:, 1], mode="markers", text=text,
                             name="dropped by cleaning", legendgroup="drops", marker=mark), 1, 1)
    fig.add_trace(go.Scatter(x=model.drops.t, y=model.drops.alt, mode="markers", text=text, showlegend=False,
                             legendgroup="drops", marker=mark), 1, 2)
    fig.add_vline(x=s["time"], line=dict(color="black", width=1, dash="dash"), row=2, col=2)
    if len(model.drops):            # the track's extent, not a far spoof's (zoom out to see those)
        lo, hi = model.enu[:, :2].min(0), model.enu[:, :2].max(0)
        pad = 0.1 * (hi - lo).max() + 10.0
        fig.update_xaxes(range=[lo[0] - pad, hi[0] + pad], row=1, col=1)
        fig.update_yaxes(range=[lo[1] - pad, hi[1] + pad], row=1, col=1)
    fig.update_yaxes(scaleanchor="x", scaleratio=1, row=1, col=1)
    fig.update_xaxes(title_text="time (s)", row=2, col=2)
    fig.update_layout(height=height, margin=dict(l=40, r=20, t=70, b=40), template="simple_white",
                      title=f"trajectory {model.traj_id}: t = {s['t']} ({s['time']:.0f} s)",
                      legend=dict(orientation="h", y=-0.16))
    return fig


def view(model: TrajectoryModel, k: int = 0):
    """The explorer as a :class:`~.display.Shown`: controls over :func:`figure`."""
    from .display import Shown, controls, player, sync

    still = figure(model, k)
    if (found := controls(still)) is None:
        return Shown(None, still, model)
    w, live = found
    pick = w.Dropdown(options=[str(t) for t in model.ids], value=str(model.traj_id), description="trajectory")
    slider, play = player(w, len(model.steps), k, "step", 400)
    names = [p.name for p in model.predictors]
    toggles = {n: w.Checkbox(value=True, description=registry.label(n), indent=False) for n in names}

    def redraw(*_):
        sync(live, figure(model, slider.value))
        for n, box in toggles.items():
            for trace in live.data:
                if trace.legendgroup == n:
                    trace.visible = box.value

    def repick(change):
        model.select(model.ids[[str(t) for t in model.ids].index(change["new"])])
        slider.max = play.max = len(model.steps) - 1
        slider.value = min(slider.value, slider.max)
        redraw()

    pick.observe(repick, names="value")
    slider.observe(redraw, names="value")
    for box in toggles.values():
        box.observe(redraw, names="value")
    controls = w.HBox([pick, play, slider])
    return Shown(w.VBox([controls, w.HBox(list(toggles.values())), live]), still, model)


def explore(data, predictors=MOTION, traj_id=None, physics=None, train=None, window: int = 15,
            horizon: int = 2, formulation: str = "next", step: int = 0, drops=None, drop_rules=None):
    """``explore.trajectory``: the explorer on ``data`` (a DataFrame in the tidy schema or a user's CSV),
    ``predictors`` (motion models by name, or fitted predictors), starting at trajectory ``traj_id``
    (default the first) and row ``step`` of its predictions. ``drops``: the cleaning log of ``data`` (a
    CSV's own by default), whose dropped reports the map and profile mark (``drop_rules``: which rules)."""
    predictors = arguments.names("predictors", predictors)
    window, horizon = arguments.integer("window", window, 2, 128), arguments.integer("horizon", horizon, 1, 32)
    formulation = arguments.choice("formulation", formulation, ("next", "at"))
    step = arguments.integer("step", step)
    df, log = load(data)
    arguments.table("data", df)
    model = TrajectoryModel(df, predictors_for(predictors, horizon, physics, train), window, horizon, formulation,
                            drops if drops is not None else log, drop_rules, traj_id)
    if step >= len(model.steps):
        raise ConfigError(f"step must be an integer from 0 to {len(model.steps) - 1} (the predictions of "
                          f"{model.traj_id}), not {step}")
    return view(model, step)
