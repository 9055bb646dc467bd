"""Partitioned input: a file, a folder or a glob of CSV/Parquet files, split into partitions of whole flights."""
from __future__ import annotations

import glob as globlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..core.errors import DataError
from ..data import sources
from ..data.schema import validate, with_ids

SUFFIXES = (".csv", ".parquet", ".pq")
DEFAULT_PARTITION_FLIGHTS = 50


def discover(data) -> list[Path]:
    """The CSV/Parquet files of ``data``: itself (a file), those in it (a folder, not recursive)
    or those matching it (a glob such as ``archive/2024-*.parquet``), sorted by path."""
    text = str(data)
    path = Path(text)
    if path.is_file():
        return [path]
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in SUFFIXES)
        if not files:
            raise DataError(f"the folder holds no CSV or Parquet file ({', '.join(SUFFIXES)})", file=path)
        return files
    if globlib.has_magic(text):
        files = sorted(Path(p) for p in globlib.glob(text) if Path(p).is_file() and Path(p).suffix.lower() in SUFFIXES)
        if not files:
            raise DataError("the pattern matches no CSV or Parquet file", file=text)
        return files
    raise DataError("file not found", file=path)


def is_parquet(path: Path) -> bool:
    return Path(path).suffix.lower() in (".parquet", ".pq")


def _schema_name(columns: dict, header, wanted: str) -> str | None:
    """The file column that becomes schema column ``wanted`` under the mapping ``columns``."""
    for c in header:
        if columns.get(c, c) == wanted:
            return c
    return None


def _parquet_header(path: Path) -> list[str]:
    import pyarrow.parquet as pq

    try:
        return list(pq.read_schema(path).names)
    except Exception as exc:          # noqa: BLE001  (pyarrow raises several kinds for a bad file)
        raise DataError(f"not a readable Parquet file: {exc}", file=path) from None


def read_parquet(path, columns: dict | None = None, time_unit: str = "s", alt_unit: str = "m",
                 time_origin=None) -> pd.DataFrame:
    """A Parquet file into the tidy schema, with the same column mapping, units and checks as
    :func:`rlstm_utils.data.sources.read_csv` (errors name the file, the column and the row)."""
    path, columns = Path(path), dict(columns or {})
    if time_unit not in sources.TIME_UNITS:
        raise DataError(f"time_unit must be one of {list(sources.TIME_UNITS)}, not {time_unit!r}", file=path)
    if alt_unit not in sources.ALT_UNITS:
        raise DataError(f"alt_unit must be one of {list(sources.ALT_UNITS)}, not {alt_unit!r}", file=path)
    header = _parquet_header(path)
    if not header:
        raise DataError("the file has no columns", file=path)
    sources._check_header(header, columns, path)
    try:
        df = pd.read_parquet(path).rename(columns=columns)
    except Exception as exc:          # noqa: BLE001
        raise DataError(f"not a readable Parquet file: {exc}", file=path) from None
    for col in sources.IDS:           # identifiers as text, missing ones an error naming the row
        if col in df:
            empty = df[col].isna() | (df[col].astype(str).str.strip() == "")
            if empty.any():
                raise DataError("missing identifier", file=path, column=col,
                                row=int(np.flatnonzero(empty.to_numpy())[0]))
            df[col] = df[col].astype(str)
    df = with_ids(df, path)
    if "t" in df and time_unit == "datetime":
        ts = pd.to_datetime(df["t"], errors="coerce", utc=True)
        bad = ts.isna() & df["t"].notna()
        if bad.any():
            raise DataError(f"unreadable time {df['t'][bad].iloc[0]!r}", file=path, column="t",
                            row=int(np.flatnonzero(bad.to_numpy())[0]))
        df["t"] = (ts - (ts.min() if time_origin is None else pd.Timestamp(time_origin))).dt.total_seconds()
    out = validate(df, file=path)
    if time_unit in sources.PER_SECOND:
        out["t"] = out["t"] / sources.PER_SECOND[time_unit]
    if alt_unit == "ft":
        out["alt"] = out["alt"] * sources.FEET
    out["source"] = path.name
    return out


def read_file(path, columns=None, time_unit="s", alt_unit="m", time_origin=None) -> pd.DataFrame:
    """One file of an archive, CSV (:func:`rlstm_utils.data.sources.read_csv`) or Parquet (:func:`read_parquet`)."""
    reader = read_parquet if is_parquet(path) else sources.read_csv
    return reader(path, columns=columns, time_unit=time_unit, alt_unit=alt_unit, time_origin=time_origin)


def index_file(path, columns=None, time_unit="s") -> dict:
    """What partitioning needs from one file, read cheaply (the id and, for datetimes, the time
    column only): its flights in order of appearance, their report counts, its earliest time."""
    from ..studies.user_data import _sha256

    path, columns = Path(path), dict(columns or {})
    if not is_parquet(path):
        sources._check_file(path)
        header = sources.read_header(path)
    else:
        header = _parquet_header(path)
    if not header:
        raise DataError("the file is empty", file=path)
    sources._check_header(header, columns, path)
    fcol = _schema_name(columns, header, "flight_id") or _schema_name(columns, header, "traj_id")
    tcol = _schema_name(columns, header, "t") if time_unit == "datetime" else None
    if fcol is None:
        raise DataError(f"no flight_id or traj_id column; its columns are {header}", file=path, column="flight_id")
    use = [fcol] + ([tcol] if tcol else [])
    try:
        if is_parquet(path):
            df = pd.read_parquet(path, columns=use)
        else:
            df = pd.read_csv(path, usecols=use, dtype=str, keep_default_na=False, encoding="utf-8-sig",
                             na_values={c: ([""] if c == fcol else list(sources.NA_TEXT)) for c in use})
    except DataError:
        raise
    except Exception:                 # noqa: BLE001  (the full read names the fault and its line)
        read_file(path, columns, time_unit)
        raise
    ids = df[fcol].dropna().astype(str)
    counts = ids.value_counts(sort=False)
    t_min = None
    if tcol:
        ts = pd.to_datetime(df[tcol], errors="coerce", utc=True)
        t_min = ts.min() if ts.notna().any() else None
    return dict(path=str(path), sha256=_sha256(path), rows=len(df),
                flights={str(k): int(v) for k, v in counts.reindex(pd.unique(ids)).items()}, t_min=t_min)


@dataclass(frozen=True)
class Partition:
    """A task's share of the archive: whole flights and the files that hold them."""

    number: int
    flights: tuple
    files: tuple
    rows: int = 0
    meta: dict = field(default_factory=dict, compare=False)


def plan(indexes: list[dict], partition_flights: int = DEFAULT_PARTITION_FLIGHTS) -> list[Partition]:
    """Split the flights of ``indexes`` (from :func:`index_file`, in file order) into partitions of
    ``partition_flights`` whole flights: flights ordered by the first file that holds them, then by
    id, so a partition mostly reads one file; a flight spread over files keeps all its rows."""
    if partition_flights < 1:
        raise DataError(f"--partition-flights must be >= 1, not {partition_flights}")
    rows, later, firsts = {}, {}, []          # reports per flight; files after its first; each file's new flights
    for k, ix in enumerate(indexes):
        new = []
        for f, n in ix["flights"].items():
            if f in rows:
                rows[f] += n
                later.setdefault(f, []).append(k)
            else:
                rows[f] = n
                new.append(f)
        new.sort()
        firsts.append(new)
    parts, flights, files = [], [], set()

    def close() -> None:
        parts.append(Partition(len(parts), tuple(flights), tuple(indexes[j]["path"] for j in sorted(files)),
                               sum(rows[f] for f in flights)))
        flights.clear()
        files.clear()

    for k, new in enumerate(firsts):         # by first file, then by id
        for f in new:
            flights.append(f)
            files.add(k)
            files.update(later.get(f, ()))
            if len(flights) == partition_flights:
                close()
    if flights:
        close()
    return parts


def time_origin(indexes: list[dict]):
    """One origin for every file of the archive (datetime times): the earliest report of all."""
    mins = [ix["t_min"] for ix in indexes if ix.get("t_min") is not None]
    return min(mins) if mins else None


def load_partition(part: Partition, columns=None, time_unit="s", alt_unit="m", origin=None) -> pd.DataFrame:
    """The raw reports of ``part``'s flights, every file read through the column mapping and units,
    in file order (each flight keeps its own row order)."""
    want = set(part.flights)
    frames = []
    for path in part.files:
        df = read_file(path, columns, time_unit, alt_unit, origin)
        frames.append(df[df.flight_id.astype(str).isin(want)])
    return pd.concat(frames, ignore_index=True)
