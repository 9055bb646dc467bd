"""How sure a count is: bootstrap intervals by encounter, a paired test between two detectors, and
whether a conflict probability means what it says.

* :func:`per_encounter` turns a detector's classified encounters (:func:`rlstm_utils.encounters.operating.table`)
  into one row per encounter of the set: ``failed`` (its loss of separation missed, late or short) and
  ``incorrect`` (its alert on a pair that never came near);
* :func:`bootstrap` resamples encounters with replacement -- the unit that was drawn -- and gives 95 %
  percentile intervals of each detector's failed and incorrect counts and of its failures over a
  reference detector's (the same resampled encounters for every detector: a paired interval);
* :func:`mcnemar` is the exact paired test on the losses that one detector fails and the other does not;
* :func:`reliability` bins conflict probabilities against the outcome "the pair loses separation within
  the look-ahead" and gives the Brier score.
"""
from __future__ import annotations

from math import comb

import numpy as np
import pandas as pd

FAILED = ("missed", "late", "short")


def per_encounter(table: pd.DataFrame, truth: pd.DataFrame) -> pd.DataFrame:
    """One row per encounter of ``truth`` (index ``encounter``): ``los``, ``failed`` (0/1), ``incorrect``
    (its pair's incorrect alerts, 0/1). An incorrect alert on a pair of two encounters (never on these
    sets: their sites are kilometres apart) is counted in ``attrs["unmatched_incorrect"]``."""
    key = {tuple(sorted(p)): e for p, e in zip(zip(truth.a_hex, truth.b_hex), truth.encounter)}
    out = pd.DataFrame({"encounter": truth.encounter.to_numpy(), "los": truth.los.to_numpy(bool),
                        "failed": 0, "incorrect": 0}).set_index("encounter")
    enc = table.pair.map(key)
    failed = table.los & table.cls.isin(FAILED)
    out.loc[enc[failed & enc.notna()].astype(int).to_numpy(), "failed"] = 1
    wrong = table.cls == "incorrect"
    out.loc[enc[wrong & enc.notna()].astype(int).to_numpy(), "incorrect"] = 1
    out.attrs["unmatched_incorrect"] = int((wrong & enc.isna()).sum())
    return out


def bootstrap(per: dict, reference: str = "kf", n: int = 2000, seed: int = 0, level: float = 0.95) -> pd.DataFrame:
    """``per``: detector -> :func:`per_encounter` on the same encounters. One row per detector: ``failed``,
    ``incorrect`` and their intervals ``*_lo``/``*_hi``; ``vs_ref`` (failed over the reference's failed) and
    its interval, from the same resamples."""
    names = list(per)
    index = per[names[0]].index
    for k in names:
        if not per[k].index.equals(index):
            raise ValueError(f"detector {k!r} was scored on other encounters than {names[0]!r}")
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, len(index), size=(n, len(index)))
    q = [(1 - level) / 2 * 100, (1 + level) / 2 * 100]
    f = {k: per[k].failed.to_numpy()[draws].sum(1) for k in names}
    w = {k: per[k].incorrect.to_numpy()[draws].sum(1) + per[k].attrs.get("unmatched_incorrect", 0) for k in names}
    rows = []
    for k in names:
        row = {"detector": k, "encounters": len(index), "losses": int(per[k].los.sum()),
               "failed": int(per[k].failed.sum()), "incorrect": int(per[k].incorrect.sum())
               + per[k].attrs.get("unmatched_incorrect", 0)}
        row["failed_lo"], row["failed_hi"] = np.percentile(f[k], q)
        row["incorrect_lo"], row["incorrect_hi"] = np.percentile(w[k], q)
        if reference in per:
            ref = per[reference].failed.sum()
            row["vs_ref"] = row["failed"] / ref if ref else np.nan
            ratio = f[k] / np.where(f[reference] > 0, f[reference], np.nan)
            finite = ratio[np.isfinite(ratio)]      # resamples where the reference failed at least once
            row["vs_ref_lo"], row["vs_ref_hi"] = np.percentile(finite, q) if len(finite) else (np.nan, np.nan)
        rows.append(row)
    return pd.DataFrame(rows)


def mcnemar(a: pd.DataFrame, b: pd.DataFrame) -> dict:
    """The exact two-sided McNemar test on the losses of separation: ``only_a`` fails (b does not),
    ``only_b``, and the probability of a split at least this uneven if both failed alike."""
    if not a.index.equals(b.index):
        raise ValueError("the two detectors were scored on different encounters")
    loss = a.los.to_numpy(bool)
    fa, fb = a.failed.to_numpy()[loss], b.failed.to_numpy()[loss]
    only_a, only_b = int(((fa == 1) & (fb == 0)).sum()), int(((fa == 0) & (fb == 1)).sum())
    m = only_a + only_b
    k = min(only_a, only_b)
    p = min(1.0, 2 * sum(comb(m, i) for i in range(k + 1)) / 2 ** m) if m else 1.0
    return {"only_a": only_a, "only_b": only_b, "p_value": p}


BINS = (0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0001)


def outcomes(events, truth: pd.DataFrame, base_s: float, lookahead_s: float = 30.0) -> pd.DataFrame:
    """Every conflict probability a :class:`rlstm_utils.encounters.operating.Recorder` kept (the probe keeps
    pairs at its floor or more) with its outcome: did the pair lose separation in ``[now, now + lookahead_s]``?"""
    los = {tuple(sorted(p)): (s, e) for p, s, e, lost in zip(zip(truth.a_hex, truth.b_hex), truth.los_start,
                                                               truth.los_end, truth.los) if lost}
    rows = []
    for kind, now, found in events:
        if kind != "observe":
            continue
        t = now - base_s
        for c in found:
            if c["probability"] is None:
                continue
            span = los.get(tuple(sorted((c["a"], c["b"]))))
            rows.append((c["probability"], span is not None and span[0] <= t + lookahead_s and span[1] >= t))
    return pd.DataFrame(rows, columns=["p", "outcome"])


def reliability(outcome: pd.DataFrame, bins=BINS) -> tuple[pd.DataFrame, float]:
    """(one row per probability bin: ``n``, mean ``p``, observed ``frequency``; the Brier score)."""
    if not len(outcome):
        return pd.DataFrame(columns=["lo", "hi", "n", "p", "frequency"]), float("nan")
    cut = pd.cut(outcome.p, bins, right=False)
    g = outcome.groupby(cut, observed=True)
    table = pd.DataFrame({"lo": [iv.left for iv in g.groups], "hi": [min(iv.right, 1.0) for iv in g.groups],
                          "n": g.size().to_numpy(), "p": g.p.mean().to_numpy(),
                          "frequency": g.outcome.mean().to_numpy()})
    brier = float(((outcome.p - outcome.outcome.astype(float)) ** 2).mean())
    return table, brier


__all__ = ["BINS", "FAILED", "bootstrap", "mcnemar", "outcomes", "per_encounter", "reliability"]
