"""Each encounter's alert history judged against the truth, as open-loop alerting evaluations score it.

An alert of a pair is *up* from its ``new`` record to its ``closed`` record (to the end, if never closed).
With the true loss of separation of a pair over ``[t_s, t_e]`` and the required warning ``t_req`` (15 s; 25 s
is the stricter variant), a pair that loses separation gets exactly one class:

``correct``  an alert up at or before ``t_s - t_req`` and up without a gap until ``t_s``;
``short``    an alert by ``t_s - t_req``, but none of them lasts until ``t_s``;
``late``     the first alert in ``(t_s - t_req, t_e]``;
``missed``   no alert by ``t_e``.

``early`` is reported beside (a correct alert first raised more than ``t_early`` before ``t_s``): not a
failure. A pair that does not lose separation but is alerted is ``incorrect`` when it never enters the
*allowed zone* -- within ``k`` times the minima (k = 3: 150 m and 45 m at once) -- and ``valid``
otherwise (an alert there is neither right nor wrong). ``jitter`` counts an encounter's alerts raised
(off-to-on transitions).
"""
from __future__ import annotations

import math
from datetime import datetime

import numpy as np
import pandas as pd

from ..feeds.sbs import DEFAULT_BASE

LOSS_CLASSES = ("correct", "short", "late", "missed")


def intervals(records, base: datetime = DEFAULT_BASE) -> dict[tuple[str, str], list[tuple[float, float]]]:
    """Alert records -> for each pair (sorted hex idents), its alerts' (up, down) in seconds from ``base``."""
    t0 = base.timestamp()
    up: dict = {}
    out: dict = {}
    for r in records:
        pair = tuple(sorted((r["a"], r["b"])))
        t = datetime.fromisoformat(r["t"].replace("Z", "+00:00")).timestamp() - t0
        if r["state"] == "new":
            up[pair] = t
        elif r["state"] == "closed" and pair in up:
            out.setdefault(pair, []).append((up.pop(pair), t))
    for pair, t in up.items():
        out.setdefault(pair, []).append((t, math.inf))
    return out


def classify_loss(alerts: list[tuple[float, float]], t_s: float, t_e: float, t_req: float = 15.0) -> str:
    """The class of a pair that loses separation over ``[t_s, t_e]``, from its alerts' (up, down)."""
    need = t_s - t_req
    if any(a <= need and b >= t_s for a, b in alerts):
        return "correct"
    if any(a <= need for a, _ in alerts):
        return "short"
    if any(a <= t_e for a, _ in alerts):
        return "late"
    return "missed"


def classify(records, truth: pd.DataFrame, t_req: float = 15.0, t_early: float = 90.0, k: float = 3.0,
             min_h: float = 50.0, min_v: float = 15.0, base: datetime = DEFAULT_BASE) -> pd.DataFrame:
    """One row per encounter -- every pair that lost separation, and every other pair that was alerted --
    with ``los``, ``cls``, ``first_alert`` and ``warning_s`` (``t_s`` minus the first alert), ``early`` and
    ``jitter``. ``truth`` is :func:`.scenario.truth`'s table (pairs not in it never came within 3x the minima)."""
    ups = intervals(records, base)
    rows = []
    known = set()
    for r in truth.itertuples():
        pair = tuple(sorted((r.a_hex, r.b_hex)))
        known.add(pair)
        alerts = ups.get(pair, [])
        severity = max(r.h_cpa_m / min_h, r.v_cpa_m / min_v)
        if r.los:
            cls = classify_loss(alerts, r.los_start, r.los_end, t_req)
            first = min((a for a, _ in alerts if a <= r.los_end), default=np.nan)
            rows.append({"pair": pair, "los": True, "cls": cls, "first_alert": first,
                         "warning_s": r.los_start - first, "early": cls == "correct" and r.los_start - first > t_early,
                         "jitter": len(alerts), "planned": r.planned})
        elif alerts:
            rows.append({"pair": pair, "los": False, "cls": "valid" if severity < k else "incorrect",
                         "first_alert": alerts[0][0], "warning_s": np.nan, "early": False, "jitter": len(alerts),
                         "planned": r.planned})
    for pair, alerts in ups.items():
        if pair not in known:
            rows.append({"pair": pair, "los": False, "cls": "incorrect", "first_alert": alerts[0][0],
                         "warning_s": np.nan, "early": False, "jitter": len(alerts), "planned": "none"})
    return pd.DataFrame(rows, columns=["pair", "los", "cls", "first_alert", "warning_s", "early", "jitter",
                                       "planned"])


def rates(table: pd.DataFrame) -> dict:
    """Counts per class, the losses' warning-time quartiles and the mean jitter of alerted encounters."""
    loss = table[table.los]
    out = {"losses": len(loss), **{c: int((loss.cls == c).sum()) for c in LOSS_CLASSES},
           "early": int(loss.early.sum()), "incorrect": int((table.cls == "incorrect").sum()),
           "valid": int((table.cls == "valid").sum())}
    w = loss.warning_s.dropna()
    out.update({f"warning_s_p{q}": float(np.percentile(w, q)) if len(w) else None for q in (25, 50, 75)})
    alerted = table[table.jitter > 0]
    out["jitter_mean"] = float(alerted.jitter.mean()) if len(alerted) else 0.0
    return out


__all__ = ["LOSS_CLASSES", "classify", "classify_loss", "intervals", "rates"]
