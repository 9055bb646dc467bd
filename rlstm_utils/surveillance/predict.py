"""Prediction for all active tracks at once, at given future times.

A predictor is any object with ``name``, ``kind`` (``"learned"`` or
``"motion"``) and ``predict_at(X, T, tau_f)``: windows ``X`` (N, W, 3)
lat/lon/alt, their times ``T`` (N, W) in seconds, and future times ``tau_f``
(N, H) in seconds after each window's last report; it returns (N, H, 3)
lat/lon/alt. A learned online predictor may also have ``update(track_ids, X, T)``
(called with every track's newest window before predicting) and ``window``
(the points it needs). :func:`predict_tracks` runs the learned predictor on
tracks long enough for it and the motion model on the rest. :class:`LearnedAdapter`
puts a :class:`~rlstm_utils.predictors.residual.ResidualPredictor` (chapter 6's
network over a motion prior) behind this interface.

The motion models are those of :mod:`rlstm_utils.predictors.baselines`; they assume the
next reports come at the window's mean interval, so :func:`predict_at` asks
their ``_predict_local`` for the given times instead.
"""
from __future__ import annotations

import itertools
import json
from typing import Protocol, runtime_checkable

import numpy as np

from ..core.threads import one_blas_thread
from ..data import geo
from ..predictors import baselines, kinematics

WINDOW, HORIZON = 15, 2              # the paper's window and horizon
LOOKAHEAD_S = (10.0, 20.0, 30.0)     # extra horizons long enough for conflict probing


@runtime_checkable
class Predictor(Protocol):
    name: str
    kind: str

    def predict_at(self, X: np.ndarray, T: np.ndarray, tau_f: np.ndarray) -> np.ndarray: ...


def predict_at(model: kinematics.MotionModel, X: np.ndarray, T: np.ndarray, tau_f: np.ndarray,
               **params) -> np.ndarray:
    """``model``'s positions (N, H, 3) at ``tau_f`` (N, H) seconds after each window's last report."""
    P, tau, ref = kinematics.to_local(np.asarray(X, float), np.asarray(T, float))
    return kinematics.to_geodetic(model._predict_local(P, tau, np.asarray(tau_f, float), **params), ref)


class MotionPredictor:
    """A :class:`~rlstm_utils.predictors.kinematics.MotionModel` behind the predictor interface."""

    kind = "motion"

    def __init__(self, model: kinematics.MotionModel):
        self.model = model
        self.name = model.name

    @property
    def window(self) -> int:
        """Points it looks at: the fitted ``m`` of a polynomial fit, else the whole window."""
        return int(self.model.params.get("m", WINDOW))

    def predict_at(self, X: np.ndarray, T: np.ndarray, tau_f: np.ndarray) -> np.ndarray:
        return predict_at(self.model, X, T, tau_f)


class LearnedAdapter:
    """A predictor with ``predict_at(X, T, tau_f) -> (R, N, H, 3)`` (one prediction per repeat, as
    :meth:`~rlstm_utils.predictors.residual.ResidualPredictor.predict_at` returns) behind the
    service's interface: ``predict_at`` returns (N, H, 3), the mean over the repeats (``repeat=None``)
    or one repeat. The service only asks it for full windows of ``window`` points (tracks with
    ``window + HORIZON`` points); :func:`.conflicts.calibrate` calibrates it on those windows only.
    """

    kind = "learned"

    def __init__(self, predictor, repeat: int | None = None, name: str | None = None):
        self.predictor, self.repeat = predictor, repeat
        self.name = name or getattr(predictor, "name", type(predictor).__name__.lower())
        model = getattr(predictor, "model", None)
        self.window = int(getattr(model, "window", WINDOW))

    def predict_at(self, X: np.ndarray, T: np.ndarray, tau_f: np.ndarray) -> np.ndarray:
        out = np.asarray(self.predictor.predict_at(X, T, tau_f), float)
        if out.ndim == 3:                  # already one prediction per window
            return out
        return out.mean(0) if self.repeat is None else out[self.repeat]


def motion(name: str, **params) -> MotionPredictor:
    """The motion model called ``name`` (``cv``, ``ca``, ``kf``) as a predictor."""
    if name not in baselines.PHYSICS:
        raise ValueError(f"unknown motion model {name!r}: choose from {sorted(baselines.PHYSICS)}")
    return MotionPredictor(baselines.PHYSICS[name](**params))


def _plain(x):
    """``x`` as a JSON value: NumPy scalars and arrays as Python numbers and lists."""
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"{type(x).__name__} is not a setting describe() can record")


def describe(predictor) -> dict:
    """What a predictor's errors depend on besides its name, as JSON values (so that saved error radii
    are only reused for the same predictor): a motion model's settings; a network's weights (a digest),
    its local frame (prior and scales) and plausibility gates; a mixture's prior weights and settings,
    and its experts; an adapter's repeat. Recursive."""
    out = {"name": getattr(predictor, "name", type(predictor).__name__)}
    model = getattr(predictor, "model", None)
    if isinstance(predictor, kinematics.MotionModel):
        out["params"] = predictor.params
    elif isinstance(model, kinematics.MotionModel):
        out["params"] = model.params
    elif model is not None and hasattr(model, "flat"):
        out["weights"] = kinematics._digest(model.flat.detach().cpu().numpy()).hex()[:16]
    net = getattr(predictor, "net", None)
    if net is not None and hasattr(net, "digest"):      # the look-ahead network: its weights, and its prior
        out["weights"] = net.digest()
        out["prior"] = describe(predictor.prior)
    frame = getattr(predictor, "frame", None)
    if frame is not None and hasattr(frame, "to_dict"):
        out["frame"] = frame.to_dict()
    if hasattr(predictor, "gate_speed"):
        out["gates"] = [predictor.gate_speed, getattr(predictor, "gate_sigma", None)]
    mixture = getattr(predictor, "mixture", None)
    if mixture is not None:
        out["mixture"] = {k: getattr(mixture, k, None) for k in ("forget", "pseudo", "power", "val_mse")}
    experts = getattr(predictor, "experts", None)
    if experts is not None:
        out["experts"] = [describe(e) for e in experts]
    inner = getattr(predictor, "predictor", None)
    if inner is not None:
        out["predictor"], out["repeat"] = describe(inner), getattr(predictor, "repeat", None)
    return json.loads(json.dumps(out, default=_plain))    # tuples as lists: comparable with a file's


def horizons(T: np.ndarray, next_reports: int = HORIZON, lookahead=LOOKAHEAD_S) -> np.ndarray:
    """Future times (N, next_reports + len(lookahead)): the next reports at each window's mean
    interval, then the fixed look-ahead times (seconds after the last report). A window padded at the start
    (copies of its first report, at its time) has its mean interval over its real reports only."""
    T = np.asarray(T, float)
    steps = np.maximum((np.diff(T, axis=1) > 0).sum(1), 1)    # a one-report window: 1
    mean_dt = (T[:, -1] - T[:, 0]) / steps
    nxt = mean_dt[:, None] * np.arange(1, next_reports + 1)
    return np.concatenate([nxt, np.broadcast_to(np.asarray(lookahead, float), (len(T), len(lookahead)))], 1)


def predict_tracks(tracks, slots: np.ndarray, tau_of, motion_model: Predictor,
                   learned: Predictor | None = None, min_learned: int = WINDOW + HORIZON,
                   window: int = WINDOW) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Predict every slot in ``slots`` (each with >= 2 points), grouped by window length.

    ``tau_of(T)`` gives the future times for windows ``T``. Tracks with at least
    ``min_learned`` points go to ``learned`` (when given) with ``window`` points;
    the others to ``motion_model`` with all their points up to ``window`` (or the
    motion model's own ``window``, the points it looks at, if smaller).
    A learned predictor with ``min_points`` and ``pads`` (:class:`~rlstm_utils.predictors.lookahead.LookAhead`)
    takes tracks from its ``min_points``, all at once in windows of its own ``window`` points, padded at the start;
    one with ``accepts(X, T, motion_model)`` (:class:`~rlstm_utils.predictors.hindcast.Hindcast`) only the tracks
    it accepts, the others going to ``motion_model``.
    Returns tau_f (n, H), positions (n, H, 3) lat/lon/alt, and the predictor name per slot.
    """
    slots = np.asarray(slots, int)
    n_pts = np.minimum(tracks.points(slots), min(window, getattr(motion_model, "window", window)))
    pads = getattr(learned, "pads", False)
    if pads:
        min_learned, learned_window = learned.min_points, learned.window
    else:
        learned_window = window
    use_learned = np.zeros(len(slots), bool) if learned is None else tracks.points(slots) >= min_learned
    if use_learned.any() and callable(getattr(learned, "accepts", None)):   # a gated learned predictor says where
        idx = np.flatnonzero(use_learned)                                     # (:mod:`..predictors.hindcast`)
        X, T = tracks.windows(slots[idx], int(learned_window), pad=pads)
        with one_blas_thread():
            use_learned[idx[~learned.accepts(X, T, motion_model)]] = False
    taus, preds, names = [None] * len(slots), [None] * len(slots), [""] * len(slots)
    groups = [(learned, use_learned, learned_window)] if learned is not None else []
    groups += [(motion_model, ~use_learned & (n_pts == w), w) for w in np.unique(n_pts[~use_learned])]
    for model, mask, w in groups:
        idx = np.flatnonzero(mask)
        if not len(idx):
            continue
        X, T = tracks.windows(slots[idx], int(w), pad=pads and model is learned)
        if model is learned and hasattr(learned, "update"):
            learned.update([tracks.hex_of[s] for s in slots[idx]], X, T)
        tau = tau_of(T)
        with one_blas_thread():               # a batch is small: BLAS threads would only wait on each other
            out = model.predict_at(X, T, tau)
        for k, i in enumerate(idx):
            taus[i], preds[i], names[i] = tau[k], out[k], model.name
    H = len(taus[0]) if len(slots) else 0
    return (np.array(taus).reshape(len(slots), H), np.array(preds).reshape(len(slots), H, 3), names)


def shown_windows(predictor) -> dict:
    """The windows the service shows ``predictor`` (``window``, ``min_points`` of :func:`window_errors`): a motion
    model every window from 2 points, a learned predictor (``kind == "learned"``) windows of its ``window`` points,
    or from its ``min_points`` where it has one (fewer while a track is younger)."""
    if getattr(predictor, "kind", "motion") == "learned":
        w = int(getattr(predictor, "window", WINDOW))
        return dict(window=w, min_points=int(getattr(predictor, "min_points", w)))
    return {}


def online_windows(df, window: int = WINDOW, min_points: int = 2):
    """Every window the service sees along each trajectory of a tidy table, grouped by length.

    Yields (w, X, T, rows): windows of the ``w`` latest points ending at each report
    (w = min(points so far, ``window``), at least ``min_points``) and the table row
    index of each window's last report.
    """
    for w in range(min_points, window + 1):
        Xs, Ts, rows = [], [], []
        for _, g in df.groupby("traj_id", sort=False):
            n = len(g)
            ends = np.arange(w - 1, n) if w == window else np.array([w - 1]) if n >= w else np.array([], int)
            if not len(ends):
                continue
            idx = ends[:, None] - w + 1 + np.arange(w)
            pts = g[["lat", "lon", "alt"]].to_numpy(float)
            Xs.append(pts[idx])
            Ts.append(g.t.to_numpy(float)[idx])
            rows.append(g.index.to_numpy()[ends])
        if Xs:
            yield w, np.concatenate(Xs), np.concatenate(Ts), np.concatenate(rows)


def window_errors(predictor: Predictor, df, lags, window: int = WINDOW, truth: bool = True, min_points: int = 2):
    """For each group of windows the service would see (:func:`online_windows`): ``(X, T, tau, eh, ev)``,
    the windows, their look-ahead times and ``predictor``'s horizontal and vertical errors (n, len(lags)).

    The target is the true position (``*_true`` columns, when ``truth`` and present; otherwise the reports)
    linearly interpolated at the future time; futures past a trajectory's end are NaN.
    """
    cols = ["lat_true", "lon_true", "alt_true"] if truth and "lat_true" in df else ["lat", "lon", "alt"]
    df = df.reset_index(drop=True)
    lags = np.asarray(lags, float)
    flights = {tid: (g.t.to_numpy(float), g[cols].to_numpy(float)) for tid, g in df.groupby("traj_id", sort=False)}
    for _, X, T, rows in online_windows(df, window, min_points):
        tau = np.broadcast_to(lags, (len(T), len(lags)))
        pred = predictor.predict_at(X, T, tau)
        target = np.full(pred.shape, np.nan)
        traj = df.traj_id.to_numpy()[rows]
        for tid in np.unique(traj):
            t, values = flights[tid]
            k = traj == tid
            tf = T[k, -1:] + lags
            inside = tf <= t[-1]
            for c in range(len(cols)):
                target[k, :, c] = np.where(inside, np.interp(tf, t, values[:, c]), np.nan)
        e, n, _u = geo.geodetic_to_enu(pred[..., 0], pred[..., 1], pred[..., 2],
                                      target[..., 0], target[..., 1], target[..., 2])
        yield X, T, tau, np.hypot(e, n), np.abs(pred[..., 2] - target[..., 2])


def errors_at(predictor: Predictor, df, lags, window: int = WINDOW,
              truth: bool = True, min_points: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal and vertical errors (n, len(lags)) of ``predictor`` on a tidy table, at ``lags`` seconds
    after each report, over every window the service would see (:func:`window_errors`)."""
    parts = [(eh, ev) for *_, eh, ev in window_errors(predictor, df, lags, window, truth, min_points)]
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def fit_at(model: kinematics.MotionModel, df, lags, window: int = WINDOW) -> kinematics.MotionModel:
    """Grid-search ``model``'s settings for the least mean 3D error at ``lags`` (training data only)."""
    model.params = {k: v[0] for k, v in model.grid.items()}
    for group in model.groups or (tuple(model.grid),):
        scores = {}
        for values in itertools.product(*(model.grid[k] for k in group)):
            params = {**model.params, **dict(zip(group, values))}
            trial = type(model)(horizon=model.horizon, **params)
            eh, ev = errors_at(MotionPredictor(trial), df, lags, window, truth=False)
            scores[values] = float(np.nanmean(np.hypot(eh, ev)))
        model.params.update(zip(group, min(scores, key=scores.get)))
    return model


__all__ = [
    "HORIZON",
    "LOOKAHEAD_S",
    "WINDOW",
    "LearnedAdapter",
    "MotionPredictor",
    "Predictor",
    "describe",
    "errors_at",
    "fit_at",
    "horizons",
    "motion",
    "online_windows",
    "predict_at",
    "window_errors",
    "predict_tracks",
    "shown_windows",
]
