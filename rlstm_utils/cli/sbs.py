"""``sbs``: write a trajectory CSV (the project's schema) as SBS-1 BaseStation text, for replay."""
from __future__ import annotations

import logging
import sys
from pathlib import Path

log = logging.getLogger("rlstm_utils")


def add_parser(sub):
    s = sub.add_parser("sbs", help="write a tidy trajectory CSV as SBS-1/BaseStation text")
    s.add_argument("--data", required=True, type=Path, help="CSV with traj_id, flight_id, t, lat, lon, alt")
    s.add_argument("--out", required=True, type=Path, help="SBS text file to write")
    return s


def run(args) -> int:
    from ..data import sources
    from ..data.schema import DataError
    from ..feeds import sbs

    try:
        df = sources.read_csv(args.data)
    except DataError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    df = _writable_reports(df, args.data)
    n = sbs.write_sbs(df, args.out)
    print(f"wrote {n:,} SBS lines for {df.traj_id.nunique()} trajectories to {args.out}")
    return 0


def _writable_reports(df, path):
    """The rows SBS can carry (a time, and a position on the globe); the others are left out and
    counted on stderr, with the first one named."""
    import numpy as np

    t, lat, lon, alt = (df[c].to_numpy(float) for c in ("t", "lat", "lon", "alt"))
    ok = np.isfinite(t) & np.isfinite(lat) & np.isfinite(lon) & np.isfinite(alt) & (np.abs(lat) <= 90) & \
        (np.abs(lon) <= 180)
    if not ok.all():
        first = df[~ok].iloc[0]
        log.warning("%s: left out %d of %d rows with a missing or non-finite t, lat, lon or alt, or a position "
                    "off the globe (the first: traj_id %s, t %s, lat %s, lon %s, alt %s)", path, int((~ok).sum()),
                    len(df), first.traj_id, first.t, first.lat, first.lon, first.alt)
    return df[ok]
