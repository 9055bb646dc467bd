"""``summary.csv`` as exact sums that add up across partitions.

Every statistic of ``summary.csv`` is a count or a mean, so a partition of the predictions can be
reduced to counts and **exact** sums per (model, repeat): :func:`partial` of each partition,
:func:`merge` of the partials, :func:`finish` into the summary table. A sum is held as a Python
integer in units of 2**-1126 (below the smallest subnormal double, 2**-1074, by the 52 bits a
subnormal's mantissa is shifted), so adding partials loses nothing and does not depend on the order
or the partition sizes; each mean is then the exact mean rounded once to the nearest double
(integer true division is correctly rounded). The in-process summary
(:func:`rlstm_utils.studies.user_data.summarise`) is computed the same way, so a partitioned run's
``summary.csv`` is the in-process one to the last bit, whatever the partitioning.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from . import metrics

SCALE = 1126                       # a sum is an int count of 2**-SCALE
_SUMS = {"j3d": "j3d_geodesic_m", "north": "north_m", "east": "east_m", "up": "jz_m"}   # summary column sources


def exact_sum(values) -> tuple[int, float]:
    """The exact sum of ``values`` as ``(integer in units of 2**-SCALE over the finite values,
    float sum of the non-finite ones: 0.0, inf, -inf or nan)``."""
    v = np.asarray(values, dtype=np.float64).ravel()
    finite = np.isfinite(v)
    special = float(v[~finite].sum()) if not finite.all() else 0.0
    v = v[finite & (v != 0)]
    if not len(v):
        return 0, special
    total = 0
    for sign, part in ((1, v[v > 0]), (-1, -v[v < 0])):
        if not len(part):
            continue
        m, e = np.frexp(part)                            # part = m * 2**e, 0.5 <= m < 1
        mant = (m * 2.0 ** 53).astype(np.int64)          # exact: 53-bit integers
        order = np.argsort(e, kind="stable")
        e, mant = e[order], mant[order]
        starts = np.flatnonzero(np.r_[True, e[1:] != e[:-1]])
        hi = np.add.reduceat(mant >> 26, starts)         # < 2**27 each: no int64 overflow below 2**36 values
        lo = np.add.reduceat(mant & ((1 << 26) - 1), starts)
        for ex, h, lw in zip(e[starts].tolist(), hi.tolist(), lo.tolist()):
            total += sign * (((h << 26) + lw) << (ex - 53 + SCALE))
    return total, special


def _mean(total: int, special: float, n: int) -> float:
    if n == 0:
        return math.nan
    if special != 0.0:                                   # True for NaN too
        return special                                   # an infinite or NaN term, as numpy's mean gives
    return total / (n << SCALE)


def partial(results: pd.DataFrame) -> dict:
    """Counts and exact sums of one table of predictions, per (model, repeat): rows, invalid rows,
    rows with a geodesic 3D error and its sum, valid rows and the sums of their absolute errors
    north, east and up."""
    repeat = results["repeat"] if "repeat" in results else pd.Series(0, index=results.index)
    ok = metrics.valid(results)
    j3d = results.j3d_geodesic_m.to_numpy(float)
    has_j3d = ~np.isnan(j3d)                             # pandas' mean skips NaN only
    axes = {name: np.abs(results[_SUMS[name]].to_numpy(float)) for name in ("north", "east", "up")}
    out = {}
    for (model, rep), idx in results.groupby([results.model, repeat], sort=True).indices.items():
        g_ok, g_j = ok[idx], has_j3d[idx]
        rec = dict(n=len(idx), invalid=int((~g_ok).sum()), n_j3d=int(g_j.sum()), n_valid=int(g_ok.sum()))
        rec["j3d"] = exact_sum(j3d[idx][g_j])
        for name, v in axes.items():
            rec[name] = exact_sum(v[idx][g_ok])
        out[(str(model), int(rep))] = rec
    return out


def merge(partials) -> dict:
    """The partials added up key by key (exact: integers, and the non-finite terms as floats)."""
    out: dict = {}
    for p in partials:
        for key, rec in p.items():
            acc = out.setdefault(key, dict(n=0, invalid=0, n_j3d=0, n_valid=0, **{k: (0, 0.0) for k in _SUMS}))
            for k in ("n", "invalid", "n_j3d", "n_valid"):
                acc[k] += rec[k]
            for k in _SUMS:
                acc[k] = (acc[k][0] + rec[k][0], acc[k][1] + rec[k][1])
    return out


def repeat_means(sums: dict) -> pd.Series:
    """The mean geodesic 3D error per (model, repeat), each the exact mean rounded once (NaN for a
    repeat without an error to average)."""
    keys = sorted(sums)
    return pd.Series([_mean(*sums[k]["j3d"], sums[k]["n_j3d"]) for k in keys], dtype=float,
                     index=pd.MultiIndex.from_tuples(keys, names=["model", "repeat"]), name="j3d_geodesic_m")


def finish(sums: dict) -> pd.DataFrame:
    """``summary.csv`` from merged sums: one row per model (repeats pooled), sorted by mean geodesic
    3D error (ties in model order)."""
    from ..predictors import registry

    models = sorted({m for m, _ in sums})
    per = {m: merge({m: v} for k, v in sorted(sums.items()) if k[0] == m)[m] for m in models}
    rows = [dict(model=m, kind=registry.kind(m) if m in registry.names() else "", n_predictions=r["n"],
                 n_invalid=r["invalid"], j3d_geodesic_m=_mean(*r["j3d"], r["n_j3d"]),
                 mae_north_m=_mean(*r["north"], r["n_valid"]), mae_east_m=_mean(*r["east"], r["n_valid"]),
                 mae_up_m=_mean(*r["up"], r["n_valid"])) for m, r in per.items()]
    cols = ["model", "kind", "n_predictions", "n_invalid", "j3d_geodesic_m", "mae_north_m", "mae_east_m", "mae_up_m"]
    table = pd.DataFrame(rows, columns=cols).astype({"n_predictions": np.int64, "n_invalid": np.int64})
    return table.sort_values("j3d_geodesic_m", kind="stable")
