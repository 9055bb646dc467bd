"""Data sources. Each returns the tidy schema of :mod:`rlstm_utils.data.schema`.

* :func:`adsb_real` -- recorded ADS-B (OpenSky Network) bundled with ``traffic``;
* :func:`rlstm_utils.data.simulate.simulate` -- the ``uav-sim`` generator;
* :func:`read_csv` -- your own file, with a column mapping.

:func:`load` picks one by name and :func:`materialise` writes it to
``data/raw/<dataset>/`` exactly once.
"""
from __future__ import annotations

import csv
import json
import logging
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from ..core import paths
from . import hints
from . import simulate as sim
from .schema import REQUIRED, DataError, validate, with_ids

log = logging.getLogger(__name__)

FEET = 0.3048
KNOT = 1852.0 / 3600.0
EMS_SAMPLES = ("rega_sg", "rega_zh", "samu31")   # emergency helicopters
COLLECTIONS = ("quickstart",)                      # ~200 flights around Paris


def _traffic_samples(names):
    with warnings.catch_warnings():   # traffic imports tqdm.auto, which warns in a kernel without ipywidgets
        warnings.filterwarnings("ignore", message="IProgress not found")
        from traffic.data import samples  # heavy import: only when needed

    for name in names:
        obj = getattr(samples, name)
        df = obj.data.copy()
        if "flight_id" not in df.columns:  # a Traffic of many aircraft: one flight each
            df["flight_id"] = (f"{name}-" + df["icao24"].astype(str)) if "icao24" in df else name
        else:
            df["flight_id"] = f"{name}-" + df["flight_id"].astype(str)
        df["sample"] = name
        yield df


def from_traffic(df: pd.DataFrame) -> pd.DataFrame:
    """Convert a ``traffic`` data frame to the tidy schema.

    ``traffic`` columns: ``timestamp`` (UTC), ``latitude``/``longitude`` (deg),
    ``altitude`` (barometric, **feet**), ``groundspeed`` (knots), ``track``
    (deg), ``vertical_rate`` (ft/min). ``t`` is seconds since the flight's
    first report; rows keep their recorded order (nothing is sorted here).
    """
    ts = pd.to_datetime(df["timestamp"], utc=True)
    t0 = ts.groupby(df["flight_id"]).transform("min")
    out = pd.DataFrame({
        "traj_id": df["flight_id"].astype(str),
        "flight_id": df["flight_id"].astype(str),
        "t": (ts - t0).dt.total_seconds().astype(float),
        "lat": pd.to_numeric(df["latitude"], errors="coerce").astype(float),
        "lon": pd.to_numeric(df["longitude"], errors="coerce").astype(float),
        "alt": pd.to_numeric(df["altitude"], errors="coerce").astype(float) * FEET,
    })
    if "groundspeed" in df:
        out["gs"] = pd.to_numeric(df["groundspeed"], errors="coerce").astype(float) * KNOT
    out["source"] = df.get("sample", "traffic")
    out["timestamp"] = ts
    return out.reset_index(drop=True)


def adsb_real(max_alt_m: float = 1524.0, max_gs_kt: float = 160.0,
              samples: tuple = EMS_SAMPLES + COLLECTIONS) -> pd.DataFrame:
    """Recorded ADS-B from ``traffic.data.samples``: the airborne, low and slow reports.

    Keeps reports with ``onground`` not true, altitude below ``max_alt_m``
    (default 5,000 ft) and ground speed below ``max_gs_kt``: helicopters and
    aircraft close to the ground, the closest recorded analogue of UAV flight.
    Reports stay at their native ~1 s rate; thinning to 2-3 s happens in
    cleaning, after duplicates and spikes are removed.

    The result is cached in :func:`.paths.cache_dir` as Parquet, keyed by the installed ``traffic``
    version and these arguments (importing ``traffic`` and converting its samples takes seconds).

    >>> df = adsb_real(samples=("rega_zh",))
    >>> df.flight_id.unique().tolist(), bool(df.alt.max() < 1524.0)
    (['rega_zh-4b43ac'], True)
    """
    import hashlib
    from importlib.metadata import version

    key = json.dumps([version("traffic"), max_alt_m, max_gs_kt, list(samples)])
    cached = paths.cache_dir() / f"traffic-samples-{hashlib.sha256(key.encode()).hexdigest()[:16]}.parquet"
    if cached.exists():
        try:
            return pd.read_parquet(cached)
        except Exception as exc:   # a truncated or foreign file: convert again
            log.warning("cached traffic samples %s unreadable (%s); converting them again", cached, exc)
    df = _adsb_real(max_alt_m, max_gs_kt, samples)
    cached.parent.mkdir(parents=True, exist_ok=True)
    paths.write_atomic(cached, lambda tmp: df.to_parquet(tmp, index=False))
    return df


def _adsb_real(max_alt_m: float, max_gs_kt: float, samples: tuple) -> pd.DataFrame:
    frames = []
    for df in _traffic_samples(samples):
        keep = pd.Series(True, index=df.index)
        if "onground" in df:
            onground = df["onground"].astype(object)
            keep &= ~onground.where(onground.notna(), False).astype(bool)
        keep &= pd.to_numeric(df["altitude"], errors="coerce") * FEET < max_alt_m
        if "groundspeed" in df:
            keep &= pd.to_numeric(df["groundspeed"], errors="coerce") < max_gs_kt
        frames.append(from_traffic(df[keep.astype(object).where(keep.notna(), False).astype(bool)]))
    return pd.concat(frames, ignore_index=True)


IDS = ("traj_id", "flight_id")
TIME_UNITS, ALT_UNITS = ("s", "ms", "us", "ns", "datetime"), ("m", "ft")
PER_SECOND = {"ms": 1e3, "us": 1e6, "ns": 1e9}      # units of t per second, for --time-unit
NA_TEXT = ("", "#N/A", "#N/A N/A", "#NA", "-1.#IND", "-1.#QNAN", "-NaN", "-nan", "1.#IND", "1.#QNAN",
           "<NA>", "N/A", "NA", "NULL", "NaN", "None", "n/a", "nan", "null")   # pandas' defaults


def parse_column_mapping(items: list[str] | None) -> dict:
    """``["latitude=lat", ...]`` (``--column`` options) to ``{"latitude": "lat", ...}``.

    >>> parse_column_mapping(["icao24=flight_id", "latitude=lat"])
    {'icao24': 'flight_id', 'latitude': 'lat'}
    """
    mapping: dict = {}
    for item in items or []:
        src, sep, dst = str(item).partition("=")
        src, dst = src.strip(), dst.strip()
        if not sep or not src or not dst:
            raise DataError(f"--column {item!r}: expected FILE_COLUMN=SCHEMA_NAME, e.g. --column latitude=lat")
        if src in mapping:
            raise DataError(f"--column {item!r}: column {src!r} is mapped twice")
        if dst in mapping.values():
            raise DataError(f"--column {item!r}: two file columns would both become {dst!r}")
        mapping[src] = dst
    return mapping


def _check_file(path: Path) -> None:
    """A clean error for what is not a readable text file: missing, folder, binary, compressed."""
    if not path.exists():
        raise DataError("file not found", file=path)
    if path.is_dir():
        raise DataError("is a folder, not a CSV file", file=path)
    try:
        with path.open("rb") as f:
            head = f.read(8192)
    except OSError as exc:
        raise DataError(f"cannot read the file: {exc.strerror or exc}", file=path) from None
    if head[:2] == b"\x1f\x8b":
        raise DataError("the file is gzip-compressed: decompress it first (gunzip)", file=path)
    if head[:4] == b"PK\x03\x04":
        raise DataError("the file is a zip archive: extract the CSV first", file=path)
    if b"\0" in head:
        raise DataError("the file is binary, not CSV text", file=path)


def _header(path: Path) -> list[str]:
    """The column names as written (pandas would rename a duplicate ``lat`` to ``lat.1``)."""
    with path.open(encoding="utf-8-sig", newline="") as f:
        return next((r for r in csv.reader(f) if r), [])        # blank lines before it, as pandas skips them


def _first_bad_utf8_line(path: Path) -> int:
    with path.open("rb") as f:
        for number, line in enumerate(f, 1):
            try:
                line.decode("utf-8")
            except UnicodeDecodeError:
                return number
    return 0


def _first_long_line(path: Path, n_fields: int) -> int | None:
    with path.open(encoding="utf-8-sig", newline="") as f:
        reader = csv.reader(f)
        for record in reader:
            if len(record) > n_fields:
                return reader.line_num
    return None


def _line_finder(path: Path):
    """``line_of(row)``: the file line of data row ``row`` (header: line 1; blank lines skipped)."""
    def line_of(row: int) -> int:
        with path.open(encoding="utf-8-sig", newline="") as f:
            reader = csv.reader(f)
            next((r for r in reader if r), None)            # the header, after any blank lines
            k = -1
            for record in reader:
                if record and not (len(record) == 1 and not record[0].strip()):   # pandas skips blanks
                    k += 1
                if k == row:
                    return reader.line_num
        return row + 2
    return line_of


def _check_header(header: list[str], columns: dict, path: Path) -> None:
    seen: dict = {}
    for pos, name in enumerate(header, 1):
        if name in seen:
            raise DataError(f"column name {name!r} appears twice (columns {seen[name]} and {pos})",
                            file=path, column=name)
        seen[name] = pos
    absent = [src for src in columns if src not in seen]
    if absent:
        raise DataError(f"mapped column(s) {absent} not in the file; its columns are {header}",
                        file=path, column=absent[0])
    renamed = [columns.get(c, c) for c in header]
    twice = sorted({c for c in renamed if renamed.count(c) > 1})
    if twice:
        raise DataError(f"the column mapping gives two columns named {twice[0]!r}", file=path, column=twice[0])


def _read_table(path: Path, header: list[str], columns: dict) -> pd.DataFrame:
    """The CSV with identifier columns as text (``007`` stays ``007``, ``1e3`` stays ``1e3``)."""
    ids = [c for c in header if columns.get(c, c) in IDS]
    na = {c: ([""] if c in ids else list(NA_TEXT)) for c in header}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", pd.errors.ParserWarning)   # extra fields: no silent index
            return pd.read_csv(path, dtype={c: str for c in ids}, keep_default_na=False, na_values=na,
                               encoding="utf-8-sig", index_col=False)
    except pd.errors.ParserWarning:
        hint = next((f"; the header looks {name}-separated: save the file with commas"
                     for sep, name in ((";", "semicolon"), ("\t", "tab")) if len(header) == 1 and sep in header[0]), "")
        raise DataError(f"a row has more fields than the {len(header)} columns of the header{hint}", file=path,
                        line=_first_long_line(path, len(header))) from None
    except pd.errors.EmptyDataError:
        raise DataError("the file is empty", file=path) from None
    except pd.errors.ParserError as exc:
        raise DataError(f"not a readable CSV: {exc}", file=path) from None
    except UnicodeDecodeError:
        raise DataError("the file is not UTF-8 text: save it as UTF-8", file=path,
                        line=_first_bad_utf8_line(path)) from None


def _check_ids(df: pd.DataFrame, path: Path, line_of) -> None:
    """An empty identifier is named by the column it is missing from, before any is derived."""
    for col in IDS:
        if col in df:
            empty = df[col].isna() | (df[col].astype(str).str.strip() == "")
            if empty.any():
                pos = int(np.flatnonzero(empty.to_numpy())[0])
                raise DataError("missing identifier", file=path, column=col, line=line_of(pos))


def read_header(path: Path) -> list[str]:
    """The column names of a CSV file as written; a file that is not UTF-8 text is a DataError naming
    its first bad line."""
    try:
        return _header(path)
    except UnicodeDecodeError:
        raise DataError("the file is not UTF-8 text: save it as UTF-8", file=path,
                        line=_first_bad_utf8_line(path)) from None


def read_csv(path, columns: dict | None = None, time_unit: str = "s", alt_unit: str = "m",
             traj_id: str | None = None, time_origin=None) -> pd.DataFrame:
    """Read a user's CSV into the tidy schema.

    ``columns`` maps *file* column names to schema names, e.g.
    ``{"icao24": "flight_id", "time": "t", "latitude": "lat", "longitude": "lon",
    "baroaltitude": "alt"}`` (an OpenSky state-vector export). ``time_unit`` is
    ``"s"``, ``"ms"``, ``"us"``, ``"ns"`` or ``"datetime"`` (ISO strings); ``alt_unit`` is ``"m"`` or
    ``"ft"``. Without a ``traj_id`` column each ``flight_id`` is one trajectory.
    Identifiers are read as text. Every error is a :class:`DataError` naming the
    file, the column and the file line (the header is line 1). With ``"datetime"``,
    ``t`` counts seconds from ``time_origin`` (a UTC timestamp; default: the file's
    earliest report -- :mod:`rlstm_utils.scale` passes one origin for all files of an archive).
    """
    path, columns = Path(path), dict(columns or {})
    if time_unit not in TIME_UNITS:
        raise DataError(f"time_unit must be one of {list(TIME_UNITS)}, not {time_unit!r}", file=path)
    if alt_unit not in ALT_UNITS:
        raise DataError(f"alt_unit must be one of {list(ALT_UNITS)}, not {alt_unit!r}", file=path)
    _check_file(path)
    header = read_header(path)
    if not header:
        raise DataError("the file is empty", file=path)
    _check_header(header, columns, path)
    line_of = _line_finder(path)
    df = _read_table(path, header, columns).rename(columns=columns)
    _check_ids(df, path, line_of)
    df = with_ids(df, path)
    if "t" in df and time_unit == "datetime":
        if pd.api.types.is_numeric_dtype(df["t"]):     # to_datetime would read them as nanoseconds
            raise DataError(hints.numeric_times_hint(df), file=path, column="t", line=line_of(0))
        ts = pd.to_datetime(df["t"], errors="coerce", utc=True)
        bad = ts.isna() & df["t"].notna()
        if bad.any():
            pos = int(np.flatnonzero(bad.to_numpy())[0])
            raise DataError(f"unreadable time {df['t'][bad].iloc[0]!r}", file=path, column="t",
                            line=line_of(pos))
        df["t"] = (ts - (ts.min() if time_origin is None else pd.Timestamp(time_origin))).dt.total_seconds()
    out = validate(df, file=path, line_of=line_of)
    if time_unit in PER_SECOND:
        out["t"] = out["t"] / PER_SECOND[time_unit]
    if alt_unit == "ft":
        out["alt"] = out["alt"] * FEET
    out["source"] = path.name
    return out


def load(dataset: str, **params) -> pd.DataFrame:
    """The named dataset: ``adsb-real``, ``uav-sim`` or a path to a CSV file."""
    if dataset == "adsb-real":
        return adsb_real(**params)
    if dataset == "uav-sim":
        return sim.simulate(**params)
    if str(dataset).endswith(".csv"):
        return read_csv(dataset, **params)
    raise ValueError(f"unknown dataset {dataset!r}: use 'adsb-real', 'uav-sim' or a .csv path")


def materialise(dataset: str, root: Path | None = None, **params) -> Path:
    """Write the dataset to ``data/raw/<dataset>/trajectories.csv`` once.

    If the file exists it is left untouched (raw data is immutable) -- but if
    it was written with other parameters this is an error, not a silent reuse.
    Returns the path of the CSV.
    """
    folder = paths.raw_dir(dataset, root)
    table, meta = folder / "trajectories.csv", folder / "source.json"
    wanted = {"dataset": dataset, "params": {k: list(v) if isinstance(v, tuple) else v
                                             for k, v in params.items()}}
    if table.exists():
        have = json.loads(meta.read_text()) if meta.exists() else None
        if have is not None and have != wanted:
            raise FileExistsError(
                f"{table} was written with {have['params']}, not {wanted['params']}; raw data is "
                f"never overwritten: delete the folder {folder} to regenerate it")
        log.info("raw data %s exists: reusing it unchanged", table)
        return table
    folder.mkdir(parents=True, exist_ok=True)
    df = load(dataset, **params)
    df.drop(columns=["timestamp"], errors="ignore").to_csv(table, index=False)
    meta.write_text(json.dumps(wanted, indent=1))
    return table


def read_raw(dataset: str, root: Path | None = None) -> pd.DataFrame:
    """Read ``data/raw/<dataset>/trajectories.csv`` back (validated)."""
    table = paths.raw_dir(dataset, root) / "trajectories.csv"
    df = pd.read_csv(table, dtype={"traj_id": str, "flight_id": str})
    return validate(df, file=table, line_of=_line_finder(table))


__all__ = ["REQUIRED", "adsb_real", "from_traffic", "load", "materialise", "parse_column_mapping", "read_csv",
           "read_raw"]
