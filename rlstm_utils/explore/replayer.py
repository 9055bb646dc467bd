"""The surveillance replay: the encounter scenario through the service, batch by batch.

The **model** (:class:`ReplayModel`) writes the scenario (:func:`rlstm_utils.encounters.scenario.encounters`)
as SBS, builds the service exactly as ``follow --replay`` does (:func:`rlstm_utils.surveillance.setup.build_service`
from the config :func:`rlstm_utils.encounters.scenario_study.follow` runs) and steps it through the same
records in process. After every batch it keeps a snapshot: each predicted track's last position and
predicted positions at the look-ahead times with their error radii, and the alerts open then; the alert
records are those ``follow`` writes. The **view** (:func:`view`) is the map on the service's local plane,
the alert timeline against the true losses of separation and the alert table, all at the slider's time.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from ..core.errors import ConfigError
from ..encounters import scenario, scenario_study
from ..feeds import feed, sbs
from ..surveillance.conflicts import path_at
from ..surveillance.setup import FollowConfig, build_service, follow_config
from . import arguments


class ReplayModel:
    """State (a batch) -> arrays for the scenario of ``seed`` under ``predictor`` at radius ``level``; the
    SBS file goes to ``folder`` (default a fresh temporary one), the radii are read from or calibrated into
    ``calibration`` (default ``folder``: a chapter passes the folder its ``follow`` runs calibrated in)."""

    def __init__(self, seed: int = 7, predictor: str = "cv", level: float = 0.9, folder=None, calibration=None):
        self.seed, self.predictor, self.level = seed, predictor, level
        self.df, self.truth = scenario.encounters(seed)
        folder = Path(folder or tempfile.mkdtemp(prefix="rlstm-replay-"))
        self.sbs_path = folder / f"encounters_{seed}.sbs"
        sbs.write_sbs(self.df, self.sbs_path)
        self.service = svc = build_service(self.follow_config(Path(calibration or folder)))
        self.alerts, self.snapshots = [], []
        batches = 0
        for message in feed.replay(self.sbs_path):
            self.alerts += svc.step(message)
            if svc.stats["batches"] != batches:
                batches = svc.stats["batches"]
                self._snapshot()
        self.alerts += svc.finish()
        self.grid = svc.tracks.grid
        self.times = np.array([s["t"] for s in self.snapshots])
        self.table = scenario_study.alerts_frame(self.alerts, self.truth)

    def follow_config(self, calibration: Path) -> FollowConfig:
        """The settings of ``follow`` this replay equals (:func:`rlstm_utils.encounters.scenario_study.follow`'s),
        its radii in ``calibration``."""
        radii = scenario_study.calibration_file(calibration, self.predictor, self.level)
        return follow_config(predictor=self.predictor, level=float(self.level), probe="radius", calibration=radii,
                             status_every_s=0)

    def _snapshot(self) -> None:
        svc = self.service
        n = svc._size
        act = np.flatnonzero(svc.pred_ok[:n] & (svc.tracks.count[:n] > 0))
        lag = (svc.now - svc.pred_t[act])[:, None] + svc.s
        pos = path_at(svc.pred_tau[act], svc.pred_xyz[act], svc.pred_last[act], lag)
        rh = np.zeros(lag.shape)
        for k in np.unique(svc.pred_name[act]):
            m = svc.pred_name[act] == k
            rh[m] = svc._radius(svc.names[k]).at(lag[m])[0]
        self.snapshots.append(dict(t=float(svc.now) - sbs.DEFAULT_BASE.timestamp(),
                                   hex=[svc.tracks.hex_of[s] for s in act], now=pos[:, 0], ahead=pos, radius=rh))

    def at(self, k: int) -> dict:
        """Snapshot ``k``: positions and predictions (m on the local plane), the alert events so far and the
        pairs with an alert open at that time (from the alert records themselves)."""
        s = self.snapshots[k]
        seen = self.table[self.table.t_s <= s["t"] + 1e-9]
        last = seen.drop_duplicates("id", keep="last")
        return dict(s, events=seen, open_pairs=[tuple(p) for p in last[last.state != "closed"].pair])


def _circles(centres, radii, n: int = 24):
    """Circles as one line with gaps (x, y), radius per centre."""
    a = np.r_[np.linspace(0, 2 * np.pi, n), np.nan]
    xs = (centres[:, :1] + radii[:, None] * np.cos(a)).ravel()
    ys = (centres[:, 1:2] + radii[:, None] * np.sin(a)).ravel()
    return xs, ys


def figure(model: ReplayModel, k: int, height: int = 620):
    """The replay's figure at snapshot ``k``: map (km), alert timeline and the alert table."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    s = model.at(k)
    fig = make_subplots(rows=2, cols=2, column_widths=[0.55, 0.45], row_heights=[0.55, 0.45],
                        specs=[[{"rowspan": 2}, {}], [None, {"type": "table"}]],
                        subplot_titles=(f"tracks, predictions and error radii (km), t = {s['t']:.0f} s",
                                        "alerts (bars) and true losses of separation (x)", ""),
                        horizontal_spacing=0.08, vertical_spacing=0.1)
    x, y = model.grid.xy(model.df.lat.to_numpy(), model.df.lon.to_numpy())
    gaps = np.r_[model.df.traj_id.to_numpy()[1:] != model.df.traj_id.to_numpy()[:-1], False]
    fig.add_trace(go.Scatter(x=np.insert(x / 1e3, np.flatnonzero(gaps) + 1, np.nan),
                             y=np.insert(y / 1e3, np.flatnonzero(gaps) + 1, np.nan), mode="lines", name="tracks",
                             line=dict(color="#cccccc", width=1)), 1, 1)
    now, ahead = s["now"] / 1e3, s["ahead"][:, -1] / 1e3 if len(s["ahead"]) else np.zeros((0, 3))
    cx, cy = _circles(ahead, s["radius"][:, -1] / 1e3 if len(s["radius"]) else np.zeros(0))
    fig.add_trace(go.Scatter(x=cx, y=cy, mode="lines", name="error radius at the look-ahead",
                             line=dict(color="#1f77b4", width=0.7)), 1, 1)
    seg = np.stack([now[:, :2], ahead[:, :2], np.full((len(now), 2), np.nan)], 1).reshape(-1, 2) \
        if len(now) else np.zeros((0, 2))
    fig.add_trace(go.Scatter(x=seg[:, 0], y=seg[:, 1], mode="lines", name="predicted path",
                             line=dict(color="#1f77b4", width=1, dash="dot")), 1, 1)
    fig.add_trace(go.Scatter(x=now[:, 0], y=now[:, 1], mode="markers", name="UAVs", text=s["hex"],
                             marker=dict(size=6, color="black")), 1, 1)
    where = {h: p for h, p in zip(s["hex"], now)}
    pairs = [p for p in s["open_pairs"] if p[0] in where and p[1] in where]
    link = (np.array([[*where[a][:2], *where[b][:2], np.nan, np.nan] for a, b in pairs]).reshape(-1, 2)
            if pairs else np.zeros((0, 2)))
    fig.add_trace(go.Scatter(x=link[:, 0], y=link[:, 1], mode="lines+markers", name="alert open",
                             line=dict(color="#d62728", width=3), marker=dict(size=9, color="#d62728")), 1, 1)
    order = sorted(set(model.table.pair), key=str)
    rows = {p: i for i, p in enumerate(order)}
    ev = model.table
    spans = ev.groupby("id").agg(pair=("pair", "first"), start=("t_s", "min"), end=("t_s", "max"))
    bx = np.stack([spans.start, spans.end, np.full(len(spans), np.nan)], 1).ravel()
    by = np.repeat([rows[p] for p in spans.pair], 3).astype(float)
    fig.add_trace(go.Scatter(x=bx, y=by, mode="lines", name="alert", line=dict(color="#d62728", width=6)), 1, 2)
    los = model.truth[model.truth.los]
    lpairs = [tuple(sorted(p)) for p in zip(los.a_hex, los.b_hex)]
    fig.add_trace(go.Scatter(x=los.los_start, y=[rows.get(p, -1) for p in lpairs], mode="markers",
                             name="loss of separation", marker=dict(symbol="x", size=9, color="black")), 1, 2)
    t0 = float(model.df.t.min())
    fig.add_vline(x=s["t"], line=dict(color="black", width=1, dash="dash"), row=1, col=2)
    recent = s["events"].tail(8)
    fig.add_trace(go.Table(header=dict(values=["t (s)", "pair", "state", "to conflict (s)"]),
                           cells=dict(values=[recent.t_s.round(1), ["-".join(p) for p in recent.pair],
                                              recent.state, recent.time_to_conflict_s])), 2, 2)
    fig.update_yaxes(scaleanchor="x", scaleratio=1, row=1, col=1)
    fig.update_yaxes(tickvals=list(rows.values()), ticktext=["-".join(p) for p in order], row=1, col=2)
    fig.update_xaxes(title_text=f"feed time (s; scenario starts at {t0:.0f} s)", row=1, col=2)
    fig.update_layout(height=height, template="simple_white", margin=dict(l=40, r=20, t=70, b=40),
                      title=f"scenario seed {model.seed}, {model.predictor} at level {model.level:g}: "
                            f"{len(s['open_pairs'])} alert(s) open", legend=dict(orientation="h", y=-0.06))
    return fig


def view(model: ReplayModel, k: int | None = None):
    """The replay as a :class:`~.display.Shown`: a time slider and play button over :func:`figure`."""
    from .display import Shown, controls, player, sync

    k = first_alert(model) if k is None else k
    still = figure(model, k)
    if (found := controls(still)) is None:
        return Shown(None, still, model)
    w, live = found
    slider, play = player(w, len(model.snapshots), k, "batch", 250)

    def redraw(*_):
        new = figure(model, slider.value)
        sync(live, new)
        with live.batch_update():
            live.data[-1].cells = new.data[-1].cells

    slider.observe(redraw, names="value")
    return Shown(w.VBox([w.HBox([play, slider]), live]), still, model)


def first_alert(model: ReplayModel) -> int:
    """The first snapshot with an alert open (0 if none): where a reader wants to start."""
    opened = model.table[model.table.state == "new"].t_s
    return int(min(np.searchsorted(model.times, opened.min()), len(model.times) - 1)) if len(opened) else 0


def explore(seed: int = 7, predictor: str = "cv", level: float = 0.9, folder=None, step: int | None = None,
            calibration=None):
    """``explore.replay``: the encounter scenario of ``seed`` through the service (``follow --replay``
    with ``--predictor predictor --level level --probe radius``), in process; ``calibration``: a folder
    of calibrated radii to reuse (see :class:`ReplayModel`)."""
    from ..predictors import baselines

    seed = arguments.integer("seed", seed, 0, 2**32 - 1)
    predictor = arguments.choice("predictor", predictor, baselines.PHYSICS)
    if isinstance(level, bool) or not isinstance(level, (int, float)) or not 0 <= level < 1:
        raise ConfigError(f"level must be a number >= 0 and < 1 (0: no error radius), not {level!r}")
    if step is not None:
        step = arguments.integer("step", step)
    model = ReplayModel(seed, predictor, level, folder, calibration)
    if step is not None and step >= len(model.snapshots):
        raise ConfigError(f"step must be an integer from 0 to {len(model.snapshots) - 1} (the replay's batches), "
                          f"not {step}")
    return view(model, step)
