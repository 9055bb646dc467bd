"""Detectors judged on encounters that none of them was trained or tuned on (``benchmarks/bluesky_encounters.py``).

1. The operating points are chosen where chapter 8 chooses them, on the project generator's *validation*
   encounters (:func:`rlstm_utils.encounters.pattern_study.evaluate`'s rule: the Kalman filter at its fewest
   failed plus incorrect alerts, every other detector at its fewest failures within the filter's rate of
   incorrect alerts);
2. the BlueSky test set (:mod:`.bluesky_set`, frozen seeds) is scored once at those points, and the peer
   (:mod:`.peer`, BlueSky's own detector) on the same feed;
3. every count gets a 95 % bootstrap interval by encounter, every detector a paired comparison with the
   Kalman filter (the ratio's interval and McNemar's exact test), every probability detector a
   reliability table and Brier score (:mod:`.stats`); the tables are broken down by mission and by
   whether a manned helicopter was involved.
"""
from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import pandas as pd

from ..core import paths
from ..encounters import operating
from ..encounters import pattern_study as ps
from ..feeds import sbs
from ..feeds.sbs import DEFAULT_BASE
from . import bluesky_set, peer, results_log, stats, tuned

PEER = "bluesky-cd"
T_REQ = 15.0
SHOWN = ["detector", "p_alert", "losses", "failed", "failed_lo", "failed_hi", "incorrect", "incorrect_lo",
         "incorrect_hi", "vs_ref", "vs_ref_lo", "vs_ref_hi", "mcnemar_p", "brier"]     # the columns a reader sees


def feeds(per_seed: int, folder: Path, workdir: Path | None = None, seeds=None) -> list[tuple[Path, pd.DataFrame]]:
    """The BlueSky test set: per seed, its SBS file in ``folder`` and its truth table."""
    out = []
    for seed in seeds or bluesky_set.SEEDS["test"]:
        df, truth = bluesky_set.draw(per_seed, seed, workdir=workdir)
        path = Path(folder) / f"bluesky_{seed}.sbs"
        sbs.write_sbs(df, path)
        out.append((path, truth.assign(seed=seed)))
    return out


def detector_key(label: str, kw: dict | None = None) -> str:
    """What fixes a detector: the source of the service's prediction and probing code, its options to
    :func:`rlstm_utils.encounters.operating.record` (a settings file by its content, a spread by its factors)
    and a learned predictor's weights -- a change in any is a detector change (:mod:`.results_log`)."""
    kw = dict(kw or {})
    learned = kw.pop("learned", None)
    h = hashlib.sha256(label.encode())
    root = paths.PROJECT_ROOT / "rlstm_utils"
    files = [root / "evidence" / "peer.py"] if label == PEER else sorted(
        p for d in ("surveillance", "predictors") for p in (root / d).glob("*.py"))
    for f in files:
        h.update(f.read_bytes())
    if label == PEER:
        import bluesky

        h.update(getattr(bluesky, "__version__", "").encode())
    spread = kw.pop("spread", None)
    if spread is not None:
        h.update(json.dumps(spread.to_dict(), sort_keys=True).encode())
    settings = kw.pop("motion_params", None)            # the tuned settings: by their bytes, not their path
    if settings is not None:
        h.update(Path(settings).read_bytes())
    h.update(json.dumps(kw, sort_keys=True, default=str).encode())
    for part in (learned, getattr(learned, "base", None), getattr(learned, "net", None)):
        digest = getattr(getattr(part, "net", part), "digest", None)
        if callable(digest):
            h.update(str(digest()).encode())
    return h.hexdigest()[:12]


def _with_encounter_ids(truths) -> pd.DataFrame:
    """The truths of several feeds as one table, encounters numbered apart per seed."""
    return pd.concat([t.assign(encounter=t.seed * 100_000 + t.encounter) for t in truths], ignore_index=True)


def score(test_runs: dict, chosen: dict, peer_records: list, truth_tables: list, base_s: float) -> dict:
    """``test_runs``: label -> [(events or records, truth)] on the BlueSky feeds; ``chosen``: label -> threshold
    (None: records as they are). Returns ``points`` (counts, intervals, the paired test against the Kalman
    filter), ``missions`` (failed and incorrect per pattern of either aircraft -- BlueSky's ``helicopter``
    among them -- and on formations),
    ``reliability`` and ``brier``."""
    truth = _with_encounter_ids(truth_tables)
    per, tables = {}, {}
    for label, runs in test_runs.items():
        p = chosen.get(label)
        tab = pd.concat([operating.table(operating.replay(ev, p) if p is not None else ev, tr, T_REQ)
                         for ev, tr in runs], ignore_index=True)
        tables[label] = tab
        per[label] = stats.per_encounter(tab, truth)
    tables[PEER] = pd.concat([operating.table(rec, tr, T_REQ) for rec, tr in zip(peer_records, truth_tables)],
                             ignore_index=True)
    per[PEER] = stats.per_encounter(tables[PEER], truth)
    points = stats.bootstrap(per, reference="kf")
    points.insert(1, "p_alert", [chosen.get(d) for d in points.detector])
    tests = [stats.mcnemar(per[d], per["kf"]) for d in points.detector]
    points["only_this_failed"] = [t["only_a"] for t in tests]
    points["only_kf_failed"] = [t["only_b"] for t in tests]
    points["mcnemar_p"] = [t["p_value"] for t in tests]
    for label, tab in tables.items():
        s = operating.scores(tab, len(truth))
        i = points.index[points.detector == label][0]
        for k in ("correct", "short", "late", "missed", "warning_s_p50", "neighbour_alerts"):
            points.loc[i, k] = s[k]
    missions = []
    present = sorted(set(truth.pattern_a) | set(truth.pattern_b))
    groups = {f"pattern {m}": (truth.pattern_a == m) | (truth.pattern_b == m) for m in present}
    groups["formations (neighbours)"] = truth.planned == "neighbours"
    for name, mask in groups.items():
        ids = truth.encounter[mask].to_numpy()
        for label, pe in per.items():
            sub = pe.loc[ids]
            missions.append({"group": name, "detector": label, "encounters": len(sub), "losses": int(sub.los.sum()),
                             "failed": int(sub.failed.sum()), "incorrect": int(sub.incorrect.sum())})
    rel, brier = [], {}
    for label, runs in test_runs.items():
        if chosen.get(label) is None:
            continue
        out = pd.concat([stats.outcomes(ev, tr, base_s) for ev, tr in runs], ignore_index=True)
        table, brier[label] = stats.reliability(out)
        rel.append(table.assign(detector=label))
    return dict(points=points, missions=pd.DataFrame(missions),
                reliability=pd.concat(rel, ignore_index=True) if rel else pd.DataFrame(), brier=brier)


def validation_points(runs: dict, labels) -> dict:
    """The thresholds chosen on the generator's validation encounters (and its Kalman filter's budget of
    incorrect alerts per encounter): :func:`rlstm_utils.encounters.pattern_study.evaluate` with no test set."""
    val = {(name, lb): r for (name, lb), r in runs.items() if name == "validation"}
    both = {**val, **{("test", lb): r for (_, lb), r in val.items()}}   # evaluate wants a test set: not used here
    res = ps.evaluate(both, labels)
    curves = res["curves"][res["curves"].set == "validation"]
    return dict(chosen=res["chosen"], budget=res["budget"], curves=curves)


def tuned_detectors(folder, tag: str = "", exclude=(), log=print) -> list:
    """``(label, options)`` of the Kalman filter and the IMM tuned on the look-ahead network's training seeds
    (:mod:`.tuned`), their files in ``folder``."""
    out = []
    for name, (settings, spread) in tuned.save(tuned.tune(log=log, exclude=exclude), folder, tag).items():
        out.append((f"{name}-tuned", dict(predictor=name, motion_params=Path(settings), spread=spread)))
    return out

def select(dets: list, detectors: str, tuned) -> tuple[list, dict]:
    """A benchmark's ``--detectors`` (comma-separated; empty: all) applied to ``dets``, ``(label, options)``:
    the Kalman filter, the reference, and the peer always kept; ``tuned()`` gives the tuned baselines, called only
    when they are wanted. Returns the detectors and each one's :func:`detector_key` (the peer's too); an unknown
    name is a ValueError naming the choices."""
    wanted = {d for d in detectors.split(",") if d} | {"kf", PEER} if detectors else None
    if wanted is None or wanted & {"kf-tuned", "imm-tuned"}:
        dets = dets + tuned()
    if wanted is not None:
        unknown = sorted(wanted - {lb for lb, _ in dets} - {PEER})
        if unknown:
            raise ValueError(f"--detectors: unknown {unknown}; choose from {', '.join(lb for lb, _ in dets)}")
        dets = [(lb, kw) for lb, kw in dets if lb in wanted]
    keys = {lb: detector_key(lb, kw) for lb, kw in dets}
    keys[PEER] = detector_key(PEER)
    return dets, keys


def merged(path: Path, table: pd.DataFrame) -> pd.DataFrame:
    """``table`` with the rows of ``path`` (a table written before) of the detectors it does not hold."""
    if not path.exists() or not len(table):
        return table
    old = pd.read_csv(path)
    return pd.concat([old[~old.detector.isin(set(table.detector))], table], ignore_index=True)


def score_and_publish(out: Path, name: str, set_name: str, tests: list, runs: dict, times: pd.DataFrame,
                      chosen: dict, labels, keys: dict, again: bool, version: dict, extra: dict | None = None,
                      log_only=None) -> pd.DataFrame:
    """Score test set ``name`` (its feeds ``tests``, every detector's ``runs``) at the ``chosen`` thresholds with
    the peer beside, write its tables ``<name>_*.csv`` to ``out`` (the rows of detectors not in this run kept),
    its entry to ``out``/manifest.json and one line per detector (of ``log_only``, when given) to the results
    log; returns its points. The bootstrap's resamples depend only on the encounters, so rows of detectors
    scored in another run against the same Kalman filter are comparable."""
    peer_records, peer_timing = [], []
    for path, _ in tests:
        t0 = time.perf_counter()
        records, timing = peer.detect(path)
        peer_records.append(records)
        peer_timing.append({**timing, "wall_s": round(time.perf_counter() - t0, 2), "feed": Path(path).name})
    result = score({lb: runs[name, lb] for lb in labels}, chosen["chosen"], peer_records, [t for _, t in tests],
                   DEFAULT_BASE.timestamp())
    points = result["points"]
    follow_s = times[times.set == name].groupby("detector").wall_s.sum()
    points["run_wall_s"] = [follow_s.get(d, sum(t["wall_s"] for t in peer_timing)) for d in points.detector]
    points["brier"] = [result["brier"].get(d) for d in points.detector]
    merged(out / f"{name}_points.csv", points).to_csv(out / f"{name}_points.csv", index=False)
    for part in ("missions", "reliability"):
        merged(out / f"{name}_{part}.csv", result[part]).to_csv(out / f"{name}_{part}.csv", index=False)
    pd.concat([t for _, t in tests]).drop(columns=["a_hex", "b_hex"]).to_csv(out / f"{name}_encounters.csv",
                                                                             index=False)
    manifest_path = out / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    before = manifest.get(f"ood {name}", {})
    manifest[f"ood {name}"] = {**before, **version, "test_set": set_name,
                               "encounters": int(sum(len(t) for _, t in tests)),
                               "chosen_on_validation": {**before.get("chosen_on_validation", {}), **chosen["chosen"]},
                               "kf_incorrect_rate_budget": chosen["budget"], "peer": peer_timing,
                               "detector_keys": {**before.get("detector_keys", {}), **keys}, **(extra or {})}
    manifest_path.write_text(json.dumps(manifest, indent=1))
    results_log.append(out / "log.jsonl", [
        {**version, "set": set_name, "detector": r["detector"], "detector_key": keys[r["detector"]], "again": again,
         **{k: None if pd.isna(v) else v for k, v in r.items() if k != "detector"}}
        for r in points.to_dict("records") if log_only is None or r["detector"] in log_only])
    return points


def _losses(n) -> str:
    return f"{int(n)} loss{'' if int(n) == 1 else 'es'}"


def _count(r, k: str) -> str:
    return f"{int(r[k])} [{r[f'{k}_lo']:.0f}-{r[f'{k}_hi']:.0f}]"


def verdict(points: pd.DataFrame, reliability: pd.DataFrame | None = None, name: str = "",
            reference: dict | None = None) -> str:
    """The plain reading of one test set's ``points`` (:func:`score`), Markdown: the Kalman filter, the
    detector with the fewest failures at no more incorrect alerts than it, every detector that differs from it
    beyond chance (McNemar p < 0.05), the peer, and what a probability near the filter's threshold meant.
    ``reference``: detector -> why it is shown beside but is no contender (a network that saw the held-out
    pattern)."""
    reference = reference or {}
    p = points.set_index("detector")
    kf = p.loc["kf"]
    head = f"**{name}**: " if name else ""
    lines = [f"* {head}{int(kf.encounters):,} encounters, {int(kf.losses)} losses of separation. The Kalman filter "
             f"at its validation threshold ({kf.p_alert:g}) fails {_count(kf, 'failed')} (95 % interval) with "
             f"{_count(kf, 'incorrect')} incorrect alerts."]
    for det, why in reference.items():
        if det in p.index:
            lines.append(f"* Beside, not a contender: {det}, {why}, fails {_count(p.loc[det], 'failed')}.")
    p = p.drop(index=[d for d in reference if d in p.index])
    fair = p[(p.incorrect <= kf.incorrect) & (p.index != "kf")]
    if len(fair) and fair.failed.min() < kf.failed:
        best = fair.failed.idxmin()
        b = p.loc[best]
        lines.append(f"* Fewest failures at no more incorrect alerts: **{best}**, {_count(b, 'failed')} failed, "
                     f"{b.vs_ref:.2f}x the Kalman filter [{b.vs_ref_lo:.2f}-{b.vs_ref_hi:.2f}], "
                     f"McNemar p = {b.mcnemar_p:.2g}, with {int(b.incorrect)} incorrect.")
    else:
        lines.append("* **No detector fails fewer than the Kalman filter at no more incorrect alerts.**")
    for det, r in p.iterrows():
        if det == "kf" or r.mcnemar_p >= 0.05:
            continue
        side = "fewer" if r.failed < kf.failed else "more"
        lines.append(f"* {det} fails {side} than the Kalman filter beyond chance: {_count(r, 'failed')} "
                     f"({_losses(r.only_this_failed)} only it failed, {int(r.only_kf_failed)} only the filter; "
                     f"p = {r.mcnemar_p:.2g}), at {int(r.incorrect)} incorrect alerts.")
    quiet = [d for d, r in p.iterrows() if d != "kf" and r.mcnemar_p >= 0.05]
    if quiet:
        lines.append(f"* Not told apart from the Kalman filter's failures on these encounters (p >= 0.05): "
                     f"{', '.join(quiet)}.")
    if reliability is not None and len(reliability):
        r = reliability
        rel = r[(r.detector == "kf") & (r.lo <= kf.p_alert) & (r.hi > kf.p_alert)]
        if len(rel):
            r = rel.iloc[0]
            lines.append(f"* Of the pairs the Kalman filter gave a probability of {r.lo:g}-{r.hi:g} (its threshold's "
                         f"bin), **{r.frequency:.0%}** lost separation within 30 s ({int(r.n):,} probe cycles): the "
                         "probability is a lower bound, not a frequency.")
    return "\n".join(lines)



SETS = {"bluesky": "encounters flown by BlueSky", "sparse": "held-out family: sparse reports",
        "noisy": "held-out family: noisy positions", "without-survey": "held-out pattern: survey lanes"}
REFERENCE = {"without-survey": {"lookahead": "the shipped network, which saw survey lanes in training"}}
ORDER = ("kf", "kf-tuned", "imm", "imm-tuned", "cv", "mix", "lookahead", "lookahead-no-survey", "lookahead-hindcast",
         "lookahead-no-survey-hindcast", PEER)            # the rows of a table, the reference first


def results(folder) -> list[dict]:
    """The out-of-distribution tables in ``folder`` (what the benchmarks wrote), in :data:`SETS` order: per set
    its ``name``, ``label``, manifest entry ``made``, ``points``, ``reliability`` (None where absent) and
    ``reference`` (:data:`REFERENCE`: detectors shown beside, no contenders)."""
    folder = Path(folder)
    manifest = json.loads((folder / "manifest.json").read_text()) if (folder / "manifest.json").exists() else {}
    out = []
    for name, label in SETS.items():
        path = folder / f"{name}_points.csv"
        if not path.exists():
            continue
        rel = folder / f"{name}_reliability.csv"
        points = pd.read_csv(path)
        rank = {d: k for k, d in enumerate(ORDER)}
        points = points.iloc[sorted(range(len(points)), key=lambda i: rank.get(points.detector.iloc[i], len(rank)))]
        out.append({"name": name, "label": label, "made": manifest.get(f"ood {name}", {}),
                    "points": points.reset_index(drop=True), "reliability": pd.read_csv(rel) if rel.exists() else None,
                    "reference": REFERENCE.get(name, {})})
    return out


__all__ = ["ORDER", "PEER", "REFERENCE", "SETS", "SHOWN", "T_REQ", "detector_key", "feeds", "merged", "results",
           "score", "score_and_publish", "select", "tuned_detectors", "validation_points", "verdict"]
