"""Data sources. Each returns the tidy schema of :mod:`rlstm_utils.schema`.

* :func:`adsb_real` -- recorded ADS-B (OpenSky Network) bundled with ``traffic``;
* :func:`rlstm_utils.simulate.simulate` -- the ``uav-sim`` generator;
* :func:`read_csv` -- your own file, with a column mapping.

:func:`load` picks one by name and :func:`materialise` writes it to
``data/raw/<dataset>/`` exactly once.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pandas as pd

from . import paths
from . import simulate as sim
from .schema import REQUIRED, DataError, validate

log = logging.getLogger(__name__)

FEET = 0.3048
KNOT = 1852.0 / 3600.0
EMS_SAMPLES = ("rega_sg", "rega_zh", "samu31")   # emergency helicopters
COLLECTIONS = ("quickstart",)                      # ~200 flights around Paris


def _traffic_samples(names):
    import warnings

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

    >>> df = adsb_real(samples=("rega_zh",))
    >>> df.flight_id.unique().tolist(), bool(df.alt.max() < 1524.0)
    (['rega_zh-4b43ac'], True)
    """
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


def read_csv(path, columns: dict | None = None, time_unit: str = "s", alt_unit: str = "m",
             traj_id: str | None = None) -> pd.DataFrame:
    """Read a user's CSV into the tidy schema.

    ``columns`` maps *file* column names to schema names, e.g.
    ``{"icao24": "flight_id", "time": "t", "latitude": "lat", "longitude": "lon",
    "baroaltitude": "alt"}`` (an OpenSky state-vector export). ``time_unit`` is
    ``"s"``, ``"ms"`` or ``"datetime"`` (ISO strings); ``alt_unit`` is ``"m"`` or
    ``"ft"``. Without a ``traj_id`` column each ``flight_id`` is one trajectory.
    Errors name the file, the column and the 1-based data row.
    """
    path = Path(path)
    if not path.exists():
        raise DataError("file not found", file=path)
    try:
        raw = pd.read_csv(path)
    except pd.errors.EmptyDataError:
        raise DataError("the file is empty", file=path) from None
    except pd.errors.ParserError as exc:
        raise DataError(f"not a readable CSV: {exc}", file=path) from None
    df = raw.rename(columns=columns or {})
    if "traj_id" not in df and "flight_id" in df:
        df["traj_id"] = df["flight_id"]
    if "flight_id" not in df and "traj_id" in df:
        df["flight_id"] = df["traj_id"]
    if "t" in df and time_unit == "datetime":
        ts = pd.to_datetime(df["t"], errors="coerce", utc=True)
        bad = ts.isna() & df["t"].notna()
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0]) + 1
            raise DataError(f"unreadable time {df['t'][bad].iloc[0]!r}", file=path, column="t", row=row)
        df["t"] = (ts - ts.min()).dt.total_seconds()
    out = validate(df, file=path, row_offset=1)
    if time_unit == "ms":
        out["t"] = out["t"] / 1000.0
    if alt_unit == "ft":
        out["alt"] = out["alt"] * FEET
    elif alt_unit != "m":
        raise DataError(f"alt_unit must be 'm' or 'ft', not {alt_unit!r}", file=path)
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
    csv, meta = folder / "trajectories.csv", folder / "source.json"
    wanted = {"dataset": dataset, "params": {k: list(v) if isinstance(v, tuple) else v
                                             for k, v in params.items()}}
    if csv.exists():
        have = json.loads(meta.read_text()) if meta.exists() else None
        if have is not None and have != wanted:
            raise FileExistsError(
                f"{csv} was written with {have['params']}, not {wanted['params']}; raw data is "
                f"never overwritten: delete the folder {folder} to regenerate it")
        log.info("raw data %s exists: reusing it unchanged", csv)
        return csv
    folder.mkdir(parents=True, exist_ok=True)
    df = load(dataset, **params)
    df.drop(columns=["timestamp"], errors="ignore").to_csv(csv, index=False)
    meta.write_text(json.dumps(wanted, indent=1))
    return csv


def read_raw(dataset: str, root: Path | None = None) -> pd.DataFrame:
    """Read ``data/raw/<dataset>/trajectories.csv`` back (validated)."""
    csv = paths.raw_dir(dataset, root) / "trajectories.csv"
    df = pd.read_csv(csv, dtype={"traj_id": str, "flight_id": str})
    return validate(df, file=csv, row_offset=1)


__all__ = ["adsb_real", "read_csv", "load", "materialise", "read_raw", "from_traffic", "REQUIRED"]
