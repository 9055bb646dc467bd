"""The tidy trajectory schema passed between all stages, and its validation.

One row per ADS-B report:

========== ======= ==========================================================
column     unit    meaning
========== ======= ==========================================================
traj_id    --      trajectory identifier (str)
flight_id  --      aircraft/flight the trajectory came from; splits use this
t          s       time of the report (float seconds)
lat, lon   degree  WGS84 latitude, longitude
alt        m       altitude (barometric in ADS-B)
========== ======= ==========================================================

Optional columns such as ``source``, ``gs`` (m/s) or ``*_true`` ground truth
travel along untouched.
"""
from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pandas as pd

from ..core.errors import DataError  # noqa: F401  (re-exported: `from .schema import DataError`)

REQUIRED = ("traj_id", "flight_id", "t", "lat", "lon", "alt")
NUMERIC = ("t", "lat", "lon", "alt")


def _where(pos: int, row_offset: int, line_of) -> dict:
    return {"line": line_of(pos)} if line_of is not None else {"row": pos + row_offset}


def with_ids(df: pd.DataFrame, file=None) -> pd.DataFrame:
    """``df`` as a reader got it from ``file``: the required columns checked as the file has them (``flight_id``
    or ``traj_id`` standing in for the other, so the error lists the file's own columns), then the
    missing identifier filled from the other (each flight one trajectory)."""
    missing = [c for c in ("t", "lat", "lon", "alt") if c not in df]
    if "traj_id" not in df and "flight_id" not in df:
        missing.insert(0, "flight_id (or traj_id)")
    if missing:
        raise DataError(f"missing required column(s) {missing}; found {list(df.columns)}{_separator_hint(df)}",
                        file=file, column=missing[0].split()[0])
    if "traj_id" not in df:
        df["traj_id"] = df["flight_id"]
    if "flight_id" not in df:
        df["flight_id"] = df["traj_id"]
    return df


def _separator_hint(df: pd.DataFrame) -> str:
    """A header read as one column because the file is not comma-separated."""
    for name, sep in (("semicolons", ";"), ("tabs", "\t"), ("bars", "|")):
        if any(sep in str(c) for c in df.columns):
            return f"; the header looks separated by {name}, not commas: save the file with commas"
    return ""


def _numeric_hint(col: str, value) -> str:
    """Why a value that is not a number might be there: a date and time in ``t``, or a number beyond the
    float range."""
    text = str(value).strip()
    try:
        if not math.isfinite(float(text)):
            return ": a number beyond the float range (about 3.4e38 is the largest)"
    except ValueError:
        pass
    if col == "t":
        try:
            pd.Timestamp(text)
            return ": it looks like a date and time; use --time-unit datetime (time_unit='datetime')"
        except (ValueError, TypeError):
            pass
    return ""


# the coarsest step a stored number may have, per column: a float16 latitude steps by 0.03 degrees, a
# float32 UNIX time by 128 s -- values that would be read without complaint and scored as if exact
RESOLUTION = {"t": 0.01, "lat": 2e-5, "lon": 2e-5, "alt": 0.5}


def _precision_problem(col: str, values: pd.Series) -> str:
    """Why the column's stored type cannot hold its values precisely enough ('' if it can)."""
    dtype = values.dtype
    if pd.api.types.is_bool_dtype(dtype):
        return f"a {dtype} column (true/false), not numbers"
    if not pd.api.types.is_float_dtype(dtype) or col not in RESOLUTION:
        return ""                                # text (a CSV) and integers hold what they say exactly
    v = values.to_numpy(float)
    v = v[np.isfinite(v)]
    if not len(v):
        return ""
    big = float(np.max(np.abs(v)))
    step = float(np.spacing(np.array(big, dtype=dtype)))
    if step > RESOLUTION[col]:
        return (f"stored as {dtype}, which steps by {step:g} at {big:g}: too coarse for {col!r} (at most "
                f"{RESOLUTION[col]:g}); store it as float64")
    return ""


def validate(df: pd.DataFrame, *, file=None, row_offset: int = 0,
             line_of: Callable[[int], int] | None = None) -> pd.DataFrame:
    """Check structure and types; return a copy with ``traj_id``/``flight_id`` as str.

    Raises :class:`DataError` naming the file, the column and the first bad row:
    its file line ``line_of(position)`` when a reader passes ``line_of``, else the
    row ``row_offset`` + position. Duplicated column names are an error. Values
    that are present but implausible (NaN, out of range, backwards time) are
    *not* errors here: :mod:`rlstm_utils.data.cleaning` drops and logs them.

    >>> validate(pd.DataFrame({"traj_id": [1], "flight_id": [1], "t": [0.0],
    ...                        "lat": [47.0], "lon": [8.0], "alt": [500.0]})).dtypes["traj_id"]
    dtype('O')
    """
    if df is None or len(df) == 0:
        raise DataError("no rows: the input is empty", file=file)
    dup = df.columns[df.columns.duplicated()].unique().tolist()
    if dup:
        pos = [i + 1 for i, c in enumerate(df.columns) if c == dup[0]]
        raise DataError(f"column name {dup[0]!r} appears more than once (columns {pos})",
                        file=file, column=dup[0])
    missing = [c for c in REQUIRED if c not in df.columns]
    if missing:
        raise DataError(f"missing required column(s) {missing}; found {list(df.columns)}{_separator_hint(df)}",
                        file=file, column=missing[0])
    out = df.copy()
    for col in NUMERIC:
        problem = _precision_problem(col, out[col])
        if problem:
            raise DataError(problem, file=file, column=col)
        values = pd.to_numeric(out[col], errors="coerce")
        bad = values.isna() & out[col].notna()
        if bad.any():
            pos = int(np.flatnonzero(bad.to_numpy())[0])
            raise DataError(f"non-numeric value {out[col].iloc[pos]!r}{_numeric_hint(col, out[col].iloc[pos])}",
                            file=file, column=col, **_where(pos, row_offset, line_of))
        out[col] = values.astype(float)
    for col in ("traj_id", "flight_id"):
        if out[col].isna().any():
            pos = int(np.flatnonzero(out[col].isna().to_numpy())[0])
            raise DataError("missing identifier", file=file, column=col, **_where(pos, row_offset, line_of))
        out[col] = out[col].astype(str)
    return out
