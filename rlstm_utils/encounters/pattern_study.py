"""Detectors judged on pattern encounters as open-loop alerting evaluations judge them (chapter 8 and
``benchmarks/encounters.py``).

1. :func:`feeds` draws each set's encounters (:mod:`.generator`, validation and test seeds apart)
   and writes them as SBS;
2. :func:`run` runs ``follow``'s service once per detector and feed: the probability probe recording at
   the lowest threshold (:func:`.operating.record`), the radius probe as it is;
3. :func:`evaluate` sweeps the thresholds on the validation encounters, chooses each detector's
   operating point there -- the Kalman filter's at the fewest failed (missed + late + short) plus
   incorrect alerts, every other detector's at the fewest failed alerts with no more incorrect alerts per
   encounter than the Kalman filter's point -- and reports the test encounters at those points only:
   classes at 15 s and 25 s of required warning, per flight pattern, warning times, trade-off curves.
"""
from __future__ import annotations

import time
from pathlib import Path

import pandas as pd

from ..feeds import sbs
from . import alert_classes, generator, operating

MOTION = ("cv", "kf", "imm")                  # motion models with the probability probe
RADIUS = (("kf bare minima", 0.0), ("kf radius 0.9", 0.9))
PATTERNS = ("transit", "survey", "orbit", "inspection", "delivery", "hover")
T_REQ = (15.0, 25.0)
CLASSES = ("correct", "short", "late", "missed", "incorrect")
PROFILES = {
    "paper": dict(per_seed=45, motion=MOTION, learned=True, radius=True),     # the report's time budget
    "quick": dict(per_seed=4, motion=("cv", "kf"), learned=False, radius=False),
}


def settings(profile: str) -> dict:
    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; choose from {sorted(PROFILES)}")
    return dict(PROFILES[profile])


def feeds(name: str, per_seed: int, folder: Path, paths: dict | None = None) -> list[tuple[Path, pd.DataFrame]]:
    """Set ``name`` (``validation`` or ``test``): per seed, its SBS file in ``folder`` and its truth table."""
    out = []
    for seed in generator.SEEDS[name]:
        df, truth = generator.draw(per_seed, seed, paths=paths)
        path = feed_path(folder, name, seed)
        sbs.write_sbs(df, path)
        out.append((path, truth))
    return out


def feed_path(folder: Path, name: str, seed: int) -> Path:
    """Where :func:`feeds` writes set ``name``'s feed of ``seed``."""
    return Path(folder) / f"{name}_{seed}.sbs"


def detectors(motion=MOTION, learned=None, radius: bool = True):
    """(label, keyword arguments of :func:`.operating.record`) of each detector; ``learned``: one learned predictor
    or a list, each run with its ``fallback`` motion model (``cv`` if it names none) on tracks too young for it."""
    for m in motion:
        yield m, dict(predictor=m)
    for lp in [] if learned is None else learned if isinstance(learned, (list, tuple)) else [learned]:
        yield lp.name, dict(predictor=getattr(lp, "fallback", "cv"), learned=lp)     # young tracks: its fallback
    for label, level in RADIUS if radius else ():
        yield label, dict(predictor="kf", probe="radius", level=level)


def run(sets: dict, dets, folder: Path, log=print) -> tuple[dict, pd.DataFrame]:
    """``(set, label) -> [(events or records, truth) per feed]`` and each run's wall time; the radius probe's
    radii are calibrated into ``folder``. The radius probe has no threshold to choose, so it runs on the sets
    other than ``validation`` only."""
    out, times = {}, []
    for name, fs in sets.items():
        for label, kw in dets:
            if name == "validation" and kw.get("probe") == "radius":
                continue
            runs = []
            for path, truth in fs:
                t0 = time.perf_counter()
                radius = kw.get("probe") == "radius"      # spreads come from the user's cache (cli.spread_for)
                events, records, summary = operating.record(
                    path, calibration=Path(folder) / f"radius_{label}.json" if radius else None, **kw)
                times.append({"set": name, "detector": label, "feed": path.name, "reports": summary["reports"],
                              "wall_s": round(time.perf_counter() - t0, 2)})
                runs.append((events if kw.get("probe", "probability") == "probability" else records, truth))
                if log is not None:
                    log(f"  {name} {label} {path.name}: {times[-1]['wall_s']:.0f} s")
            out[name, label] = runs
    return out, pd.DataFrame(times)


def save_recordings(runs: dict, sets: dict, label: str, folder: Path) -> None:
    """Detector ``label``'s recordings of every set (:func:`run`) and each feed's truth table, beside the feeds in
    ``folder`` (``<feed>.<label>.events.parquet``, ``<feed>.truth.parquet``), for :func:`recordings`."""
    for name, fs in sets.items():
        for (path, truth), (events, _) in zip(fs, runs[name, label]):
            operating.save_events(events, Path(folder) / f"{path.stem}.{label}.events.parquet")
            truth.to_parquet(Path(folder) / f"{path.stem}.truth.parquet", index=False)


def recordings(folder: Path, label: str) -> tuple[dict, dict]:
    """``(sets, runs)`` of the validation and test feeds as :func:`feeds` and :func:`run` made them, read back from
    the files :func:`save_recordings` wrote in ``folder`` (chapter 8 writes the Kalman filter's)."""
    sets, runs = {}, {}
    for name in ("validation", "test"):
        for seed in generator.SEEDS[name]:
            path = feed_path(folder, name, seed)
            events = path.with_name(f"{path.stem}.{label}.events.parquet")
            if not (path.exists() and events.exists()):
                raise FileNotFoundError(f"no recording of {label!r} for {path.name} in {folder}: run chapter 8 "
                                        "(notebooks/08_alerts.ipynb) with these folders first")
            truth = pd.read_parquet(path.with_name(f"{path.stem}.truth.parquet"))
            sets.setdefault(name, []).append((path, truth))
            runs.setdefault((name, label), []).append((operating.load_events(events), truth))
    return sets, runs


def tables(runs, p: float | None, t_req: float = 15.0) -> pd.DataFrame:
    """The encounters of ``runs`` classified (:func:`.operating.table`) at threshold ``p`` (None: ``runs`` hold
    alert records already, the radius probe's own or replayed ones)."""
    return pd.concat([operating.table(operating.replay(ev, p) if p is not None else ev, tr, t_req)
                      for ev, tr in runs], ignore_index=True)


def per_pattern(table: pd.DataFrame, truths) -> pd.DataFrame:
    """:func:`.operating.scores` of the encounters in which one of the UAVs flies each pattern."""
    enc = pd.concat(truths)
    rows = []
    for pat in PATTERNS:
        m = (table.pattern_a == pat) | (table.pattern_b == pat)
        n = int(((enc.pattern_a == pat) | (enc.pattern_b == pat)).sum())
        rows.append({"pattern": pat, **operating.scores(table[m], n)})
    return pd.DataFrame(rows)


def examples(runs, p: float | None, paths: dict, t_req: float = 15.0) -> list:
    """One encounter of each class of :data:`CLASSES` (where the runs have one): (class, its truth row, its
    alerts' (up, down) in feed seconds, the two true paths), for :func:`.pattern_plots.class_examples`."""
    out = []
    for cls in CLASSES:
        for events, truth in runs:
            records = operating.replay(events, p) if p is not None else events
            tab = operating.table(records, truth, t_req)
            hit = tab[(tab.cls == cls) & (tab.pattern_a != "")]
            if len(hit):
                pair = hit.pair.iloc[0]
                row = truth[[tuple(sorted(x)) == pair for x in zip(truth.a_hex, truth.b_hex)]].iloc[0]
                out.append((cls, row, alert_classes.intervals(records).get(pair, []), paths[row.a], paths[row.b]))
                break
    return out


def evaluate(runs: dict, labels) -> dict:
    """Curves on both sets, operating points chosen on validation, the test encounters at those points:
    a dict of ``curves``, ``chosen`` (label -> threshold), ``budget`` (the Kalman filter's incorrect
    alerts per validation encounter), ``points``, ``patterns`` and ``warnings`` (tables)."""
    probability = [lb for lb in labels if lb not in dict(RADIUS)]
    curves = pd.concat([operating.sweep(runs[name, lb], t_req=T_REQ).assign(set=name, detector=lb)
                        for name in ("validation", "test") for lb in probability], ignore_index=True)
    curves = curves[[c for c in curves if c != "t_req_s"] + ["t_req_s"]]
    val = curves[(curves.set == "validation") & (curves.t_req_s == 15.0)]
    kf = val[val.detector == "kf"]
    kf_p = operating.balanced(kf)
    budget = float(kf[kf.p_alert == kf_p].incorrect_rate.iloc[0])
    chosen = {lb: kf_p if lb == "kf" else operating.choose(val[val.detector == lb], budget) for lb in probability}
    rows, pats, warns = [], [], []
    for lb in labels:
        test = runs["test", lb]
        n = sum(len(tr) for _, tr in test)
        p = chosen.get(lb)
        records = [(operating.replay(ev, p) if p is not None else ev, tr) for ev, tr in test]   # once for every t
        for t in T_REQ:
            tab = tables(records, None, t)
            rows.append({"detector": lb, "p_alert": chosen.get(lb), "t_req_s": t, **operating.scores(tab, n)})
            if t == T_REQ[0]:
                pats.append(per_pattern(tab, [tr for _, tr in test]).assign(detector=lb))
                warns.append(pd.DataFrame({"detector": lb, "warning_s": tab[tab.los].warning_s.to_numpy()}))
    points = relative_to_kf(pd.DataFrame(rows))
    return dict(curves=curves, chosen=chosen, budget=budget, points=points, patterns=pd.concat(pats, ignore_index=True),
                warnings=pd.concat(warns, ignore_index=True))


def relative_to_kf(points: pd.DataFrame) -> pd.DataFrame:
    """``points`` with ``failed_vs_kf``: each detector's failures over the Kalman filter's at the same required
    warning (``t_req_s``)."""
    kf = points[points.detector == "kf"].set_index("t_req_s").failed
    return points.assign(failed_vs_kf=points.failed / points.t_req_s.map(kf).clip(lower=1))


def verdict(points: pd.DataFrame, budget: float, t_req: float = 15.0, neighbours: int = 0) -> str:
    """The plain reading of the test encounters at the operating points (Markdown); ``neighbours``: how many
    test encounters were steady neighbours."""
    p = points[points.t_req_s == t_req].set_index("detector")
    kf = p.loc["kf"]
    chosen = p[p.p_alert.notna()]
    fair = chosen[chosen.incorrect_rate <= kf.incorrect_rate + 1e-12]
    best = fair.failed.idxmin()
    gain = 1 - fair.failed.min() / max(kf.failed, 1)
    lines = [f"* **{int(kf.encounters):,} test encounters, {int(kf.losses):,} losses of separation.** "
             f"At its validation-chosen threshold ({kf.p_alert:g}) the Kalman filter with the probability probe "
             f"fails {int(kf.failed)} of them at {t_req:g} s ({kf.failed_rate:.0%}: {int(kf.missed)} missed, "
             f"{int(kf.late)} late, {int(kf.short)} short) with {int(kf.incorrect)} incorrect alerts "
             f"({kf.incorrect_rate:.3f} per encounter; the validation budget was {budget:.3f})."]
    if best == "kf" or gain <= 0:
        lines.append("* **No detector beats the Kalman filter** at its rate of incorrect alerts on the test "
                     "encounters.")
    else:
        lines.append(f"* **Fewest failures at no more incorrect alerts: {best}**, {int(fair.loc[best].failed)} failed "
                     f"({gain:.0%} fewer than the Kalman filter; the goal is 30 % fewer"
                     f"{'' if gain >= 0.3 else ', not reached'}).")
    for det, r in chosen.iterrows():
        if det != "kf" and r.incorrect_rate > kf.incorrect_rate + 1e-12:
            lines.append(f"* {det} chose its threshold on validation within the budget, but on the test encounters "
                         f"it raised {int(r.incorrect)} incorrect alerts (the Kalman filter {int(kf.incorrect)}).")
    counts = ", ".join(f"{det} {int(r.neighbour_alerts)}" for det, r in p.iterrows())
    lines.append(f"* **Steady neighbours** (side by side 300-1000 m, or stacked 80-150 m) alerted, of "
                 f"{neighbours} pairs: {counts}." if neighbours else f"* Steady neighbours alerted: {counts}.")
    for label in (lb for lb, _ in RADIUS if lb in p.index):
        r = p.loc[label]
        note = " -- fewer failures than the probability probe, at more incorrect alerts" if (
            r.failed < kf.failed and r.incorrect > kf.incorrect) else ""
        lines.append(f"* {label}: {int(r.failed)} failed, {int(r.incorrect)} incorrect{note}.")
    return "\n".join(lines)


__all__ = ["CLASSES", "MOTION", "PATTERNS", "PROFILES", "RADIUS", "T_REQ", "detectors", "evaluate", "examples",
           "feed_path", "feeds", "per_pattern", "recordings", "relative_to_kf", "run", "save_recordings", "settings",
           "tables", "verdict"]
