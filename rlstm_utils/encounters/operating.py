"""Operating points of the probability probe: one run of the service, every alert threshold replayed.

The probability probe's alerts depend on the thresholds only through the alert book: the probe
computes each pair's conflict probability whatever the thresholds, keeps the pairs at
``min(p_clear, p_alert)`` or more, and :class:`rlstm_utils.surveillance.conflicts.AlertBook` opens an alert at
``p_alert``
and keeps it while the pair stays at ``p_clear`` or more (hysteresis). So a run with both
thresholds at a floor ``p`` and a :class:`Recorder` in place of the alert book holds everything
that any run with thresholds at or above ``p`` would see; :func:`replay` feeds that record to a
fresh alert book with other thresholds and returns, record for record, the alerts that run would
have written (``tests/test_generator.py`` checks it against a real run). A threshold sweep
then costs one run of the service instead of one per threshold.

:func:`sweep` scores each threshold's alerts with the open-loop classes of :mod:`.alert_classes`;
:func:`choose` picks an operating point on *validation* encounters only.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..surveillance.conflicts import AlertBook, AlertConfig
from . import alert_classes

P_GRID = (0.001, 0.0015, 0.002, 0.003, 0.004, 0.005, 0.007, 0.01, 0.015, 0.02, 0.03, 0.05, 0.1, 0.2, 0.3, 0.5,
          0.7, 0.9)
HYSTERESIS = AlertConfig().p_alert / AlertConfig().p_clear     # 4: p_clear = p_alert / 4, as follow's defaults
# the recording run's thresholds: every (p_alert, p_alert / HYSTERESIS) swept is at or above them, so a replay
# writes what a run at those thresholds writes (at 0.001 the lowest thresholds' alerts closed early: 71 opened
# against a run's 61 at 0.0015, kf, 40 validation encounters of seed 2001)
P_FLOOR = P_GRID[0] / HYSTERESIS


class Recorder(AlertBook):
    """An alert book that also keeps every call it gets: ``(now, found)`` of each probe, the tracks
    dropped, the final close. Only what an alert record needs is kept of each conflict."""

    KEEP = ("a", "b", "t", "probability")

    def __init__(self, config: AlertConfig | None = None):
        super().__init__(config)
        self.events: list = []

    def observe(self, now, found):
        self.events.append(("observe", now, [{k: c.get(k) for k in self.KEEP} for c in found]))
        return super().observe(now, found)

    def drop(self, idents, now):
        self.events.append(("drop", now, list(idents)))
        return super().drop(idents, now)

    def close_all(self, now, *reason):
        self.events.append(("close_all", now, list(reason)))
        return super().close_all(now, *reason)


def record(sbs_path, predictor: str = "kf", learned=None, calibration=None, probe: str = "probability",
           level: float = 0.0, p_alert: float = P_FLOOR, p_clear: float = P_FLOOR, spread=None,
           **settings) -> tuple[list, list, dict]:
    """Run ``follow --replay sbs_path --predictor predictor`` in process (the service of
    :func:`rlstm_utils.surveillance.setup.build_service`, ``learned`` plugged in; ``calibration``: the radii file,
    spreads cached beside it) with a :class:`Recorder` as its alert book: (its events, its alert records, its
    summary). The probability probe records at :data:`P_FLOOR` (by default); the radius probe (at ``level``) has no
    threshold to sweep. ``settings``: more of follow's settings by field name
    (:func:`~rlstm_utils.surveillance.setup.follow_config`), e.g. ``min_h_m=9260.0, lookahead_s=(30.0, 60.0)``;
    ``spread``: the motion model's spread in place of the one ``follow`` calibrates on uav-sim flights (a tuned
    baseline, :mod:`rlstm_utils.evidence.tuned`)."""
    from ..feeds import feed
    from ..surveillance.setup import build_service, follow_config

    cfg = follow_config(predictor=predictor, probe=probe, level=level, p_alert=p_alert, p_clear=p_clear,
                        calibration=None if calibration is None else Path(calibration), status_every_s=0, **settings)
    service = build_service(cfg, None, learned)
    if spread is not None:
        service.spread[service.motion.name] = spread
    service.alerts = book = Recorder(service.alerts.config)
    summary = service.run(feed.replay(Path(sbs_path), None, service.skipped))
    return book.events, list(book.written), summary


def save_events(events: list, path) -> Path:
    """A :class:`Recorder`'s ``events`` as one table (parquet): a row per conflict of each probe (an empty probe:
    one row without a pair), per track dropped, per final close; :func:`load_events` reads it back."""
    rows = []
    for k, (kind, now, payload) in enumerate(events):
        if kind == "observe":
            part = [(k, kind, now, c["a"], c["b"], c["t"], c["probability"], None) for c in payload]
        else:
            part = [(k, kind, now, None, None, None, None, item) for item in payload]
        rows += part or [(k, kind, now, None, None, None, None, None)]
    table = pd.DataFrame(rows, columns=["event", "kind", "now", "a", "b", "t", "probability", "item"])
    table.astype({"t": float, "probability": float}).to_parquet(path, index=False)
    return Path(path)


def load_events(path) -> list:
    """The events :func:`save_events` wrote, as the :class:`Recorder` held them."""
    table = pd.read_parquet(path)
    out = []
    for _, g in table.groupby("event", sort=True):
        kind, now = g.kind.iloc[0], float(g.now.iloc[0])
        if kind == "observe":
            payload = [{"a": a, "b": b, "t": float(t), "probability": None if np.isnan(p) else float(p)}
                       for a, b, t, p in zip(g.a, g.b, g.t, g.probability) if a is not None]
        else:
            payload = [x for x in g["item"] if x is not None]
        out.append((kind, now, payload))
    return out


def replay(events, p_alert: float, p_clear: float | None = None, config: AlertConfig | None = None) -> list[dict]:
    """The alert records a run with thresholds ``p_alert`` / ``p_clear`` (default ``p_alert / 4``) would have
    written, from a :class:`Recorder`'s ``events`` recorded at thresholds no higher than them (:data:`P_FLOOR`: a
    ``p_alert`` below it is a ValueError). A ``p_clear`` below the floor is replayed as the floor: an alert closes
    once its probability falls under the floor, possibly earlier than a run at that ``p_clear`` would close it."""
    p_clear = p_alert / HYSTERESIS if p_clear is None else p_clear
    if p_alert < P_FLOOR:
        raise ValueError(f"p_alert {p_alert:g}: the events were recorded at {P_FLOOR:g} (operating.record); a lower "
                         "threshold needs them recorded again at it")
    cfg = config or AlertConfig()
    book = AlertBook(AlertConfig(min_h_m=cfg.min_h_m, min_v_m=cfg.min_v_m, update_s=cfg.update_s,
                                 close_after_s=cfg.close_after_s, p_alert=p_alert, p_clear=p_clear),
                     keep=10 ** 9)
    floor = min(p_clear, p_alert)
    for kind, now, payload in events:
        if kind == "observe":
            book.observe(now, [c for c in payload if c["probability"] is None or c["probability"] >= floor])
        elif kind == "drop":
            book.drop(payload, now)
        else:
            book.close_all(now, *payload)
    return list(book.written)


def table(records, truth: pd.DataFrame, t_req: float = 15.0, **minima) -> pd.DataFrame:
    """:func:`.alert_classes.classify`, each encounter with its flight patterns (``pattern_a``, ``pattern_b``;
    empty for an alert on a pair of two encounters); ``minima``: ``min_h``, ``min_v`` for the allowed zone
    (default the UAV minima, 50 m and 15 m)."""
    out = alert_classes.classify(records, truth, t_req=t_req, **minima)
    key = {tuple(sorted(p)): (a, b) for p, a, b in zip(zip(truth.a_hex, truth.b_hex), truth.pattern_a,
                                                           truth.pattern_b)}
    out["pattern_a"] = [key.get(p, ("", ""))[0] for p in out.pair]
    out["pattern_b"] = [key.get(p, ("", ""))[1] for p in out.pair]
    return out


def scores(tables: pd.DataFrame, encounters: int) -> dict:
    """The class counts of :func:`table` rows (:func:`.alert_classes.rates`) and two rates: ``failed_rate``,
    missed + late + short per loss of separation, and ``incorrect_rate``, incorrect alerts per encounter;
    ``neighbour_alerts``: the encounters of steady neighbours (never within 5x the minima) that alerted."""
    out = alert_classes.rates(tables)
    out["encounters"] = encounters
    out["failed"] = out["missed"] + out["late"] + out["short"]
    out["failed_rate"] = out["failed"] / max(out["losses"], 1)
    out["incorrect_rate"] = out["incorrect"] / max(encounters, 1)
    out["neighbour_alerts"] = int(((tables.planned == "neighbours") & (tables.jitter > 0)).sum())
    return out


def _pooled(tables: list) -> pd.DataFrame:
    """The feeds' tables as one. A feed where nothing alerted has all-NA alert columns; pandas warns that it will
    stop ignoring those when it picks the result's dtypes, which changes nothing here (they are float either way)."""
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "The behavior of DataFrame concatenation with empty or all-NA", FutureWarning)
        return pd.concat(tables, ignore_index=True)


def sweep(runs, grid=P_GRID, t_req: float | tuple = 15.0) -> pd.DataFrame:
    """One row per alert threshold of ``grid`` (``p_clear = p_alert / 4``): :func:`scores` of the alerts
    replayed from ``runs``, a list of (:class:`Recorder` events, truth table) -- several feeds pooled.
    ``t_req`` a tuple: the rows of each required warning in turn, with a column ``t_req_s``; each threshold
    is replayed once for all of them."""
    n = sum(len(truth) for _, truth in runs)
    many = isinstance(t_req, (tuple, list))
    rows = {t: [] for t in (t_req if many else (t_req,))}
    for p in grid:
        replayed = [(replay(events, p), truth) for events, truth in runs]
        for t, out in rows.items():
            tables = _pooled([table(records, truth, t) for records, truth in replayed])
            extra = {"t_req_s": t} if many else {}
            out.append({"p_alert": p, "p_clear": p / HYSTERESIS, **scores(tables, n), **extra})
    return pd.DataFrame([r for out in rows.values() for r in out])


def balanced(curve: pd.DataFrame) -> float:
    """The threshold with the fewest failed plus incorrect alerts on a :func:`sweep` curve (a failure and a
    nuisance weigh the same), the higher threshold on a tie."""
    cost = curve.failed + curve.incorrect
    return float(curve[cost == cost.min()].p_alert.max())


def choose(curve: pd.DataFrame, incorrect_rate: float | None = None) -> float:
    """The operating threshold on a validation ``curve`` (:func:`sweep`): the one with the fewest failed
    alerts (missed + late + short) among those with at most ``incorrect_rate`` incorrect alerts per
    encounter (default: no limit), the higher threshold on a tie (fewer nuisance alerts)."""
    ok = curve if incorrect_rate is None else curve[curve.incorrect_rate <= incorrect_rate + 1e-12]
    if not len(ok):
        ok = curve[curve.incorrect_rate == curve.incorrect_rate.min()]
    best = ok[ok.failed == ok.failed.min()]
    if incorrect_rate is None:                   # no limit: the fewest failures, then the fewest incorrect
        best = best[best.incorrect == best.incorrect.min()]
    return float(np.max(best.p_alert))


__all__ = ["HYSTERESIS", "P_FLOOR", "P_GRID", "Recorder", "balanced", "choose", "load_events", "record", "replay",
           "save_events", "scores", "sweep", "table"]
