"""Unit and plausibility hints: data that look like the wrong unit, said before they fail.

:func:`unit_hints` reads a frame in the tidy schema (``t`` in s, ``alt`` in m,
as declared by the user) and returns one sentence per suspicion, each naming
the option that would fix it; every hint is also logged as a warning.
:func:`no_trajectory_hint` explains an empty cleaning result.

=========================== ======================================= ==================
suspicion                   sign                                    option
=========================== ======================================= ==================
times in another unit       median interval outside 0.2-20 s but    ``--time-unit s|ms|us|ns``
                            inside it in s, ms, us or ns
numbers as datetimes        ``--time-unit datetime``, numeric ``t``  (an error) the unit that fits
feet given as metres        altitudes on a 25-unit grid (ft levels) ``--alt-unit ft``
feet given as metres        many vertical rates > 40 "m/s"          ``--alt-unit ft``
longitudes in 0..360 deg    lon in (180, 360], none below 0         convert: lon - 360
rows not in received order  > 5 % of a trajectory's steps go back   sort by traj_id, t
=========================== ======================================= ==================
"""
from __future__ import annotations

import logging

import numpy as np
import pandas as pd

log = logging.getLogger(__name__)

MAX_VRATE_MS = 40.0             # cleaning's limit; feet read as metres inflate rates 3.3 times
FT_GRID = 25.0                  # barometric altitude is reported in steps of 25 ft


def _steps(df: pd.DataFrame) -> pd.DataFrame:
    """Consecutive differences within each trajectory, finite and forward in time only."""
    g = df.groupby("traj_id", sort=False)
    d = pd.DataFrame({"dt": g["t"].diff(), "dalt": g["alt"].diff()})
    d = d[np.isfinite(d.dt) & np.isfinite(d.dalt) & (d.dt > 0)]
    return d


UNIT_S = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}     # seconds per unit of --time-unit
NAMES = {"s": "seconds", "ms": "milliseconds", "us": "microseconds", "ns": "nanoseconds"}
PLAUSIBLE_S = (0.2, 20.0)      # median interval between ADS-B reports of one aircraft, seconds


def _time_hints(steps: pd.DataFrame, time_unit: str = "s") -> list[str]:
    """A hint when the median interval is implausible in the declared unit but plausible in another."""
    if steps.empty or time_unit not in UNIT_S:
        return []
    dt = float(steps.dt.median())
    if PLAUSIBLE_S[0] <= dt <= PLAUSIBLE_S[1] or not dt > 0:
        return []
    for unit, per in UNIT_S.items():
        real = dt * per / UNIT_S[time_unit]
        if unit != time_unit and PLAUSIBLE_S[0] <= real <= PLAUSIBLE_S[1]:
            shown = f"{dt:,.0f}" if dt >= 1 else f"{dt:.4g}"
            return [f"the median interval between reports is {shown} s: if the times are in {NAMES[unit]}, "
                    f"use --time-unit {unit}"]
    return []


def numeric_times_hint(df: pd.DataFrame) -> str:
    """What to say when ``--time-unit datetime`` meets a ``t`` column of numbers (which pandas would read as
    nanoseconds since 1970): the unit in which their median interval between reports is plausible."""
    t = pd.to_numeric(df["t"], errors="coerce")
    dt = t.groupby(df["traj_id"], sort=False).diff() if "traj_id" in df else t.diff()
    dt = dt[np.isfinite(dt) & (dt > 0)]
    advice = "give their unit with --time-unit s, ms, us or ns"
    if len(dt):
        median = float(dt.median())
        for unit, per in UNIT_S.items():
            if PLAUSIBLE_S[0] <= median * per <= PLAUSIBLE_S[1]:
                advice = f"their median interval between reports reads {median * per:g} s in {NAMES[unit]}: " \
                         f"use --time-unit {unit}"
                break
    return ("the times are numbers, not dates and times: --time-unit datetime reads text such as "
            f"2026-01-01T10:00:00Z (numbers would be taken for nanoseconds since 1970); {advice}")


def _feet_levels(alt: np.ndarray) -> bool:
    """Most altitudes on a 25-unit grid, over several levels: feet levels read as metres."""
    alt = alt[np.isfinite(alt) & (alt != 0)]
    if len(alt) < 20 or len(np.unique(alt)) < 5:
        return False
    on_grid = np.isclose(alt / FT_GRID, np.round(alt / FT_GRID), atol=1e-6)
    return bool(on_grid.mean() > 0.9)


def _altitude_hints(df: pd.DataFrame, steps: pd.DataFrame) -> list[str]:
    out = []
    if _feet_levels(df["alt"].to_numpy(float)):
        out.append("the altitudes sit on a 25-unit grid, as barometric altitudes in feet do: "
                   "if they are in feet, use --alt-unit ft")
    if len(steps) >= 10:
        fast = float((steps.dalt.abs() / steps.dt > MAX_VRATE_MS).mean())
        if fast > 0.05:
            out.append(f"{fast:.0%} of the vertical rates exceed {MAX_VRATE_MS:g} m/s: if the altitudes "
                       f"are in feet, use --alt-unit ft (if the times are in milliseconds, --time-unit ms)")
    return out


def _longitude_hints(df: pd.DataFrame) -> list[str]:
    if "lon" not in df:
        return []
    lon = pd.to_numeric(df["lon"], errors="coerce").to_numpy(float)
    east = (lon > 180) & (lon <= 360)
    if east.any() and not (lon < 0).any():
        return [f"{east.mean():.0%} of the longitudes lie in (180, 360] deg and none below 0: they look like "
                f"the 0..360 convention, which cleaning drops as out of range; write lon - 360 where lon > 180"]
    return []


BACKWARDS = 0.05                # share of backward steps that says "not the order received"


def _order_hints(df: pd.DataFrame) -> list[str]:
    dt = df.groupby("traj_id", sort=False)["t"].diff()
    dt = dt[np.isfinite(dt)]
    back = float((dt < 0).mean()) if len(dt) >= 10 else 0.0
    if back <= BACKWARDS:
        return []
    return [f"{back:.0%} of consecutive reports of a trajectory go back in time: cleaning reads the rows in the "
            f"order they were received and drops a report older than one already received (backwards_time); "
            f"if the file is not in that order, sort it by traj_id (or flight_id) and t"]


def unit_hints(df: pd.DataFrame, warn: bool = True, time_unit: str = "s") -> list[str]:
    """Hints that ``t`` (read in ``time_unit`` and converted to seconds) is in another unit or ``alt`` not in
    metres (or the rows are not in the order received); with ``warn`` each is logged as a warning.

    >>> t = np.arange(30) * 2000.0                      # 2 s reports, written in milliseconds
    >>> unit_hints(pd.DataFrame(dict(traj_id="a", t=t, alt=100.0)))[0].endswith("--time-unit ms")
    True
    """
    if df is None or len(df) == 0 or not {"traj_id", "t", "alt"} <= set(df.columns):
        return []
    steps = _steps(df)
    hints = _time_hints(steps, time_unit)
    hints += [h for h in _altitude_hints(df, steps) if not (hints and "vertical rates" in h)]  # time explains it
    hints += _longitude_hints(df)
    hints += _order_hints(df)
    for h in hints if warn else ():
        log.warning("%s", h)
    return hints


def no_trajectory_hint(raw: pd.DataFrame, clog, min_points: int, time_unit: str = "s") -> str:
    """Why cleaning left no trajectory of ``min_points`` points: the rules that removed most, and unit hints.

    ``clog`` is the :class:`rlstm_utils.data.cleaning.CleaningLog` of the run.
    """
    parts = [f"no trajectory of at least {min_points} points is left after cleaning"]
    table = clog.table
    removed = table[~table.rule.isin(["gap", "segment"])].groupby("rule").rows.sum()
    if len(removed):
        top = removed.sort_values(ascending=False).head(3)
        parts.append("most reports were removed by " + ", ".join(f"{r} ({n:,})" for r, n in top.items()))
    splits = int(table.loc[table.rule == "gap", "rows"].sum())
    if splits:
        parts.append(f"silences split the flights {splits:,} times")
    parts += unit_hints(raw, warn=False, time_unit=time_unit)   # logged once already, before cleaning
    return "; ".join(parts)


__all__ = ["no_trajectory_hint", "numeric_times_hint", "unit_hints"]
