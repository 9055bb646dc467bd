"""The chapter's experiments: the encounter scenario through ``follow``, scored against the truth, and throughput.

* :func:`follow` runs ``follow`` itself (the configs its command line fills and
  :func:`rlstm_utils.surveillance.runner.run`) on an SBS file and returns its alerts and summary;
* :func:`score_table` puts :func:`.scenario.score` of many runs side by side,
  :func:`aggregate` sums them over scenario seeds;
* :func:`traffic` and :func:`measure` are the load of ``benchmarks/follow_throughput.py``
  (straight-flying UAVs reporting every 2 s) and one measurement of the whole chain;
* :data:`PROFILES` says how much of each the chapter does.
"""
from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..data import simulate
from ..feeds import feed, sbs
from ..surveillance import sink
from ..surveillance.service import Service, ServiceConfig
from . import scenario

PROFILES = {
    "paper": dict(scenarios=3,                       # encounter scenarios (seeds seed, seed+1, ...)
                  uavs=(50, 200, 800),               # traffic sizes for the latency measurement (more:
                  feed_s=40.0),                      # benchmarks/follow_throughput.py); 40 s: the learned
                                                     # predictor takes over once a track has 17 reports (34 s)
    "quick": dict(scenarios=1, uavs=(50, 200), feed_s=6.0),
}


def settings(profile: str) -> dict:
    """The chapter's settings for ``profile`` (``paper`` or ``quick``)."""
    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; choose from {sorted(PROFILES)}")
    return dict(PROFILES[profile])


@dataclass
class Run:
    """One ``follow`` run: its detector label, level, alert records and summary JSON."""
    label: str
    level: float
    alerts: list = field(default_factory=list)
    summary: dict = field(default_factory=dict)


def fresh_folder(path) -> Path:
    """``path``, emptied of an earlier run's files (SBS, alerts, status, calibrated radii), so that
    nothing stale is read back: ``follow`` reuses a calibration file it finds."""
    path = Path(path)
    shutil.rmtree(path, ignore_errors=True)
    path.mkdir(parents=True)
    return path


def calibration_file(folder, predictor: str, level: float) -> Path:
    """The radii file of motion model ``predictor`` at ``level`` in ``folder`` (the learned predictor's
    lies beside it: :func:`rlstm_utils.surveillance.calibration.learned_calibration`)."""
    return Path(folder) / f"radius_{predictor}_{level:g}.json"


def radii(predictor: str, level: float, learned=None, folder=None) -> dict:
    """The error radii ``follow --predictor predictor --level level`` uses, per predictor name: read
    from ``folder`` when a run calibrated them there, else calibrated (and written there)."""
    from ..surveillance import calibration, predict

    motion = predict.motion(predictor)
    path = None if folder is None else calibration_file(folder, predictor, level)
    out = {motion.name: calibration.radius_for(motion, level, path)}
    if learned is not None:
        out[learned.name] = calibration.radius_for(learned, level, calibration.learned_calibration(path, learned.name))
    return out


def follow(sbs_path, out_dir, predictor: str = "cv", level: float = 0.9, learned=None, label: str | None = None,
           calibration_dir=None, speed: float | None = None, duration: float | None = None, **settings) -> Run:
    """``python -m rlstm_utils follow --replay sbs_path --probe radius --predictor P --level L`` (alerts and summary
    written to ``out_dir``, the calibrated radii to ``calibration_dir``, default ``out_dir``: runs that share it
    calibrate each predictor and level once), with ``learned`` plugged in: the same configs the command line fills,
    run by :func:`rlstm_utils.surveillance.runner.run`. ``speed``, ``duration``: as ``--speed``, ``--duration``;
    ``settings``: more of follow's settings by field name (:func:`~rlstm_utils.surveillance.setup.follow_config`),
    e.g. ``grid_m=4000.0`` or ``probe="probability"`` (the chapter studies the radius probe)."""
    from ..surveillance import runner
    from ..surveillance.setup import follow_config

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    label = label or (predictor if learned is None else f"{learned.name}+{predictor}")
    stem = f"{label}_{level:g}"
    cfg = follow_config(**{"probe": "radius", "predictor": predictor, "level": float(level), "status_every_s": 0,
                           "calibration": calibration_file(calibration_dir or out, predictor, level), **settings})
    source = runner.RunConfig(replay=Path(sbs_path), speed=speed, duration=duration,
                              alerts=out / f"alerts_{stem}.jsonl", status=out / f"status_{stem}.json")
    code = runner.run(source, cfg, learned=learned)
    if code != 0:
        raise RuntimeError(f"follow exited {code}: {source}, {cfg}")
    alerts = sink.read_records(out / f"alerts_{stem}.jsonl")
    return Run(label, level, alerts, json.loads((out / f"status_{stem}.json").read_text()))


def origin_of(sbs_path) -> tuple[float, float]:
    """The origin of the service's grid for an SBS file: the first report of its first confirmed track
    (:mod:`rlstm_utils.surveillance.tracks`), found by the same cleaning rules."""
    from ..surveillance.tracks import Tracks

    tracks = Tracks()
    for r in feed.replay(sbs_path):
        if isinstance(r, sbs.Position):
            tracks.add(r)
            if tracks.grid.origin is not None:
                return tracks.grid.origin
    raise ValueError(f"{sbs_path}: no track is confirmed in it")


def alerts_frame(alerts, truth: pd.DataFrame | None = None, before_s: float = 120.0) -> pd.DataFrame:
    """Alert records as a table: ``t_s`` (seconds from the scenario start), ``pair`` (sorted hex idents),
    and, with ``truth``, ``true`` -- the pair really loses separation and the record lies between
    ``before_s`` before that loss and its end (how :func:`.scenario.score` matches a ``new`` alert)."""
    al = pd.DataFrame(list(alerts), columns=["t", "a", "b", "state", "sub_airspace", "time_to_conflict_s",
                                             "predictor", "id"])
    al["t_s"] = (pd.to_datetime(al.t, utc=True) - pd.Timestamp(sbs.DEFAULT_BASE)).dt.total_seconds()
    al["pair"] = [tuple(sorted(p)) for p in zip(al.a, al.b)]
    if truth is not None:
        los = truth[truth.los]
        spans = {tuple(sorted(p)): (s - before_s, e) for p, s, e in
                 zip(zip(los.a_hex, los.b_hex), los.los_start, los.los_end)}
        al["true"] = [p in spans and spans[p][0] <= t <= spans[p][1] for p, t in zip(al.pair, al.t_s)]
    return al


def score_table(runs, truth: pd.DataFrame, warning_s: float = 15.0, seed=None) -> pd.DataFrame:
    """One row per run: :func:`.scenario.score`'s totals, the latency per report (p50, p99) and the
    error radius at 10 and 30 s of each predictor it used."""
    rows = []
    for r in runs:
        totals, _ = scenario.score(r.alerts, truth, warning_s=warning_s)
        radius = {name: dict(zip(rad["lags"], rad["horizontal"])) for name, rad in r.summary["radius"].items()}
        rows.append({"detector": r.label, "level": r.level, **({} if seed is None else {"seed": seed}), **totals,
                     "latency_p50_ms": r.summary["latency_ms"]["p50"], "latency_p99_ms": r.summary["latency_ms"]["p99"],
                     "radius_10s_m": max((v.get(10.0, 0.0) for v in radius.values()), default=0.0),
                     "radius_30s_m": max((v.get(30.0, 0.0) for v in radius.values()), default=0.0)})
    return pd.DataFrame(rows)


def aggregate(scores: pd.DataFrame) -> pd.DataFrame:
    """Per (detector, level), summed over scenario seeds: losses, alerted, alerted with the warning,
    alert encounters and false alerts; recall over all losses; the least and the median warning."""
    g = scores.groupby(["detector", "level"], sort=False)
    out = g[["losses", "alerted", "alerted_by_warning", "alert_encounters", "false_alerts"]].sum()
    out.insert(2, "recall", out.alerted / out.losses)
    out["warning_s_min"] = g.warning_s_min.min()
    out["warning_s_median"] = g.warning_s_median.median()
    out["scenarios"] = g.size()
    return out.reset_index()


def findings(scores: pd.DataFrame, warning_s: float = 15.0) -> str:
    """The :func:`aggregate` table in words (Markdown): per detector and level the recall, the warning
    and the false alerts; then, of the detectors that alert every loss ``warning_s`` ahead (chapter 7's goal),
    the one with the fewest false alerts, or, when none does, the one that alerts the most losses in time."""
    lines = [f"* **{r.detector}** at level {r.level:g}: {r.alerted}/{r.losses} losses alerted, "
             f"{r.alerted_by_warning} of them >= {warning_s:g} s ahead (least {r.warning_s_min:.1f} s, median "
             f"{r.warning_s_median:.1f} s); {r.false_alerts} false of {r.alert_encounters} alert encounters"
             for r in scores.itertuples()]
    goal = scores[scores.alerted_by_warning == scores.losses]          # every loss alerted warning_s ahead
    if len(goal):
        best = goal.sort_values("false_alerts").iloc[0]
        return "\n".join(lines) + (f"\n\nEvery loss alerted at least {warning_s:g} s ahead, with the fewest false "
                                   f"alerts: **{best.detector}** at level {best.level:g}, {best.false_alerts}.")
    best = scores.sort_values(["alerted_by_warning", "false_alerts"], ascending=[False, True]).iloc[0]
    return "\n".join(lines) + (f"\n\nNo detector alerts every loss at least {warning_s:g} s ahead. The most in time: "
                               f"**{best.detector}** at level {best.level:g}, {best.alerted_by_warning} of "
                               f"{best.losses}, with {best.false_alerts} false alerts.")


MOTION = ("cv", "ca", "kf", "imm")


def reading(scores: pd.DataFrame, warning_s: float = 15.0) -> str:
    """Chapter 7's reading of the :func:`aggregate` table, in words, every number taken from it (Markdown): the
    motion models and the learned detectors at the lowest level (warning, false alerts), then what the highest
    level changes."""
    lo, hi = scores.level.min(), scores.level.max()
    at = {lvl: scores[scores.level == lvl].set_index("detector") for lvl in (lo, hi)}
    motion = [d for d in at[lo].index if d in MOTION]
    learned = [d for d in at[lo].index if d not in MOTION]

    def plural(n, word):
        return f"{int(n)} {word}{'' if int(n) == 1 else 's'}"

    def span(values, fmt="{:.0f}"):
        a, b = min(values), max(values)
        return fmt.format(a) if fmt.format(a) == fmt.format(b) else f"{fmt.format(a)}-{fmt.format(b)}"

    m = at[lo].loc[motion]
    out = [f"With the bare minima (level {lo:g}) the motion models ({', '.join(motion)}) alert "
           f"{span(m.alerted)} of {int(m.losses.iloc[0])} losses, a median {span(m.warning_s_median)} s before the "
           f"closest approach; false alerts: {', '.join(f'{d} {int(n)}' for d, n in m.false_alerts.items())}."]
    for d in learned:
        r = at[lo].loc[d]
        fewer = "fewer" if r.false_alerts < m.false_alerts.min() else "no fewer"
        out.append(f"The learned detector `{d}` alerts {int(r.alerted)} of {int(r.losses)}, {int(r.alerted_by_warning)}"
                   f" of them at least {warning_s:g} s ahead (least warning {r.warning_s_min:.1f} s), with "
                   f"{plural(r.false_alerts, 'false alert')}: {fewer} than any motion model.")
    if hi != lo:
        h = at[hi]
        out.append(f"At level {hi:g} the median warning grows to {span(h.warning_s_median)} s and the false alerts to "
                   f"{span(h.false_alerts)} (from {span(at[lo].false_alerts)}).")
        for d in learned:
            more = h.loc[d].false_alerts > h.loc[motion].false_alerts.min()
            out.append(f"`{d}` raises {int(h.loc[d].false_alerts)} there, "
                       f"{'more' if more else 'no more'} than the best motion model "
                       f"({int(h.loc[motion].false_alerts.min())}).")
    return " ".join(out)


INTERVAL_S = 2.0


def traffic(n: int, feed_s: float, seed: int = 0, per_km2: float = 4.0) -> pd.DataFrame:
    """``n`` straight-flying UAVs reporting every ~2 s for ``feed_s`` seconds, in the tidy schema
    (``per_km2`` UAVs per km^2, by default one per 0.25 km^2; 8-25 m/s, 2.5 m GNSS noise)."""
    rng = np.random.default_rng(seed)
    half = 250.0 * np.sqrt(n) * np.sqrt(4.0 / per_km2)   # the square's half side, metres
    k = int(feed_s / INTERVAL_S)
    t = rng.uniform(0, INTERVAL_S, (n, 1)) + INTERVAL_S * np.arange(k) + rng.uniform(-0.2, 0.2, (n, k))
    heading, speed = rng.uniform(0, 2 * np.pi, n), rng.uniform(8, 25, n)
    x = rng.uniform(-half, half, (n, 1)) + (speed * np.cos(heading))[:, None] * t + rng.normal(0, 2.5, (n, k))
    y = rng.uniform(-half, half, (n, 1)) + (speed * np.sin(heading))[:, None] * t + rng.normal(0, 2.5, (n, k))
    z = rng.uniform(40, 150, (n, 1)) + rng.normal(0, 1.0, (n, k))
    mpd_n, mpd_e = 110_959.0, 90_164.0                 # metres per degree at 36 N
    lat0, lon0, _ = simulate.CENTRE
    ids = np.repeat([f"u{i:05d}" for i in range(n)], k)
    return pd.DataFrame({"traj_id": ids, "flight_id": ids, "t": t.ravel(), "lat": lat0 + y.ravel() / mpd_n,
                         "lon": lon0 + x.ravel() / mpd_e, "alt": z.ravel()})


def measure(n: int, feed_s: float, motion, radius, learned=None, spread=None) -> dict:
    """Feed :func:`traffic` (``n`` UAVs, ``feed_s`` seconds) as SBS lines through :meth:`Service.step`
    as fast as possible: the realtime factor (feed seconds per wall second; >= 1 keeps up), reports
    per second, latency per report and per batch (ms), pairs probed per batch, alerts raised.
    ``radius``: error radii per predictor name (the radius probe); ``spread``: the probability probe's
    calibration per predictor name (given: that probe)."""
    lines = list(sbs.to_sbs(traffic(n, feed_s), callsign_every=10 ** 9))
    config = ServiceConfig(status_every_s=0, probe="radius" if spread is None else "probability")
    service = Service(config, motion=motion, learned=learned, radius=radius, spread=spread)
    t0 = time.perf_counter()
    for line in lines:
        service.step(line)
    service.finish()
    wall = time.perf_counter() - t0
    s = service.summary()
    return {"uavs": n, "reports": s["reports"], "wall_s": round(wall, 2), "realtime_factor": round(feed_s / wall, 2),
            "keeps_up": feed_s / wall >= 1.0, "reports_per_s": round(s["reports"] / wall),
            "latency_p50_ms": s["latency_ms"]["p50"], "latency_p95_ms": s["latency_ms"]["p95"],
            "latency_p99_ms": s["latency_ms"]["p99"], "batch_p50_ms": s["batch_ms"]["p50"],
            "batch_p99_ms": s["batch_ms"]["p99"],
            "pairs_probed_per_batch": round(s["probed_pairs"] / max(s["batches"], 1)),
            "alerts": s["alerts"].get("new", 0)}


__all__ = ["INTERVAL_S", "MOTION", "PROFILES", "Run", "aggregate", "alerts_frame", "calibration_file", "findings",
           "follow", "fresh_folder", "measure", "origin_of", "radii", "reading", "score_table", "settings",
           "traffic"]
