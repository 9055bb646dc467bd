"""SBS-1 / BaseStation text: a parser over any iterable of lines, and a writer.

ADS-B receiver software (dump1090, readsb) serves one comma-separated line per
decoded message, usually on TCP port 30003 (readsb ``net_io.c``,
``modesSendSBSOutput``); 22 fields, ``\\r\\n`` line ends, a bare ``\\r\\n`` as
heartbeat::

    MSG,3,1,1,4AC8B3,1,2019/12/10,19:10:46.320,2019/12/10,19:10:47.789,,36017,,,51.1001,10.1915,,,,,,

==== ============================================================
 1   ``MSG`` (other record types: SEL, ID, AIR, STA, CLK)
 2   transmission type: 1 identification, 3 airborne position, ...
 5   hex ident, the 24-bit ICAO address as six hex digits
 7-8 date and time the message was generated, ``2026/12/14``, ``00:32:38.123`` (readsb: UTC;
     dump1090-mutability: the receiver's local time, read with ``Parser(zone=...)``)
 11  callsign (type 1)
 12  altitude, feet (barometric; a trailing ``H`` marks geometric)
 15  latitude, 16 longitude, degrees
==== ============================================================

:func:`parse` never raises on bad input: every line it cannot use is counted by
kind in a :class:`collections.Counter` and skipped, like ``traffic``'s
``next_beast_msg``.

>>> counts = Counter()
>>> lines = [b"MSG,3,1,1,4AC8B3,1,2019/12/10,19:10:46.320,2019/12/10,19:10:47.789,,36017,,,51.1001,10.1915,,,,,,",
...          "MSG,3,1,1,ZZZZZZ,1,2019/12/10,19:10:46.320,,,,100,,,51.1,10.1,,,,,,", "garbage"]
>>> [(p.hex, round(p.alt, 1)) for p in parse(lines, counts)], dict(counts)
([('4AC8B3', 10978.0)], {'bad_ident': 1, 'not_sbs': 1})
"""
from __future__ import annotations

import calendar
import hashlib
import math
from collections import Counter
from collections.abc import Iterable, Iterator
from datetime import UTC, datetime, tzinfo
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple
from zoneinfo import ZoneInfo

import numpy as np

from ..core import paths

if TYPE_CHECKING:                       # pandas only for the tables to_sbs writes: a router imports this
    import pandas as pd

FEET = 0.3048
OTHER_RECORDS = {"SEL", "ID", "AIR", "STA", "CLK"}
MIN_ALT_M = -500.0            # as cleaning.drop_out_of_range
MAX_ALT_FT = 100_000          # readsb's bound on field 12
HEX = set("0123456789ABCDEF")
CALLSIGN = set("ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789 ")


class Position(NamedTuple):
    """An airborne position report: UNIX time (s, UTC), degrees, metres."""
    hex: str
    t: float
    lat: float
    lon: float
    alt: float


class Callsign(NamedTuple):
    """An identification message (type 1)."""
    hex: str
    t: float
    callsign: str


class Velocity(NamedTuple):
    """An airborne velocity message (type 4): ground speed (m/s), track (degrees), vertical rate (m/s)."""
    hex: str
    t: float
    speed: float
    track: float
    vrate: float


KNOT = 1852.0 / 3600.0        # m/s
FPM = FEET / 60.0             # feet per minute in m/s


class _Dates:
    """UNIX seconds of an SBS date, remembering the last few (a feed spans few days)."""

    def __init__(self):
        self.cache: dict[str, float] = {}

    def __call__(self, date: str) -> float:
        if date not in self.cache:
            y, m, d = date.split("/")
            if len(y) != 4 or not (1 <= int(m) <= 12 and 1 <= int(d) <= calendar.monthrange(int(y), int(m))[1]):
                raise ValueError(date)           # 2026/02/31 too: timegm would make it March 3
            if len(self.cache) > 8:
                self.cache.clear()
            self.cache[date] = float(calendar.timegm((int(y), int(m), int(d), 0, 0, 0)))
        return self.cache[date]


class Zone:
    """Seconds to subtract from an SBS stamp read as UTC to get UTC, for stamps in local time of ``zone``
    (an IANA name such as ``Europe/Paris``). The offset is looked up per hour of local time (zone rules
    change on the hour); in the hour repeated when summer time ends, the first pass is assumed.

    >>> paris = Zone("Europe/Paris")
    >>> paris(calendar.timegm((2026, 12, 18, 18, 0, 0))), paris(calendar.timegm((2026, 7, 1, 12, 0, 0)))
    (3600.0, 7200.0)
    """

    def __init__(self, zone: str | tzinfo):
        self.zone = ZoneInfo(zone) if isinstance(zone, str) else zone
        self.cache: dict[int, float] = {}

    def __call__(self, local_as_utc: float) -> float:
        hour = int(local_as_utc // 3600)
        if hour not in self.cache:
            if len(self.cache) > 64:
                self.cache.clear()
            wall = datetime.fromtimestamp(hour * 3600 + 1800, UTC).replace(tzinfo=self.zone)
            self.cache[hour] = wall.utcoffset().total_seconds()
        return self.cache[hour]


def _seconds(clock: str) -> float:
    h, m, s = clock.split(":")
    h, m, s = int(h), int(m), float(s)
    if not (0 <= h < 24 and 0 <= m < 60 and 0 <= s < 61):
        raise ValueError(clock)
    return h * 3600 + m * 60 + s


def _decode(line) -> str | None:
    if isinstance(line, (bytes, bytearray)):
        try:
            return line.decode("ascii")
        except UnicodeDecodeError:
            return None
    return line if isinstance(line, str) else None


class Parser:
    """Parse one line at a time (:meth:`line`); skipped lines are counted in ``counts`` by kind.
    ``zone``: the time zone of the stamps (a :class:`Zone` or an IANA name; None: UTC)."""

    def __init__(self, counts: Counter | None = None, zone: Zone | str | None = None):
        self.counts = Counter() if counts is None else counts
        self.date = _Dates()
        self.zone = Zone(zone) if isinstance(zone, str) else zone

    def line(self, raw) -> Position | Callsign | None:
        """The record of one line, or None (counted unless it is a heartbeat)."""
        line = _decode(raw)
        if line is None:
            return self._skip("garbled")
        line = line.strip()
        if not line:
            return None
        f = line.split(",")
        if f[0] != "MSG":
            return self._skip("other_type" if f[0] in OTHER_RECORDS else "not_sbs")
        kind = f[1] if len(f) > 1 else ""
        if kind not in ("1", "3", "4"):
            return self._skip("other_type" if kind in set("25678") else "not_sbs")
        if len(f) < {"1": 11, "3": 16, "4": 17}[kind]:
            return self._skip("truncated")
        ident = f[4].upper()
        if len(ident) != 6 or not HEX.issuperset(ident):
            return self._skip("bad_ident")
        try:
            t = self.date(f[6]) + _seconds(f[7])
        except ValueError:
            return self._skip("bad_time")
        if self.zone is not None:
            t -= self.zone(t)
        if kind == "1":
            call = f[10].strip().upper()
            if not call or len(call) > 8 or not CALLSIGN.issuperset(call):
                return self._skip("bad_callsign")
            return Callsign(ident, t, call)
        if kind == "4":
            return self._velocity(ident, t, f)
        if not f[14] or not f[15]:
            return self._skip("no_position")
        if not f[11]:
            return self._skip("no_altitude")
        try:
            lat, lon = float(f[14]), float(f[15])
            alt = float(f[11].rstrip("H")) * FEET
        except ValueError:
            return self._skip("bad_number")
        if not (abs(lat) <= 90 and abs(lon) <= 180 and MIN_ALT_M <= alt <= MAX_ALT_FT * FEET) \
                or (lat == 0 and lon == 0):   # NaN fails the comparisons; readsb rejects (0, 0)
            return self._skip("out_of_range")
        return Position(ident, t, lat, lon, alt)

    def _velocity(self, ident: str, t: float, f: list) -> Velocity | None:
        """Fields 13, 14 and 17: ground speed (kt), track (deg), vertical rate (ft/min; may be empty)."""
        if not f[12]:
            return self._skip("no_velocity")
        try:
            speed, track = float(f[12]) * KNOT, float(f[13] or "nan")
            vrate = float(f[16]) * FPM if f[16] else float("nan")
        except ValueError:
            return self._skip("bad_number")
        if not 0 <= speed <= 1000.0:              # NaN fails too; 1,000 m/s: no aircraft
            return self._skip("out_of_range")
        return Velocity(ident, t, speed, track, vrate)

    def _skip(self, kind: str) -> None:
        self.counts[kind] += 1


def parse(lines: Iterable, counts: Counter | None = None,
          zone: Zone | str | None = None) -> Iterator[Position | Callsign]:
    """Yield a :class:`Position` per usable ``MSG,3`` line, a :class:`Callsign` per ``MSG,1`` and a
    :class:`Velocity` per ``MSG,4``.

    ``lines``: str or bytes, with or without line ends. Skipped lines are counted
    in ``counts`` by kind: ``not_sbs``, ``garbled`` (not ASCII), ``truncated``,
    ``bad_ident``, ``bad_time``, ``bad_number``, ``no_position``, ``no_altitude``,
    ``out_of_range``, ``bad_callsign``, ``no_velocity``, ``other_type`` (valid, but not type 1, 3 or 4).
    Heartbeats (empty lines) are not counted. ``zone``: the stamps' time zone (None: UTC), as :class:`Parser`.
    """
    parser = Parser(counts, zone)
    for raw in lines:
        rec = parser.line(raw)
        if rec is not None:
            yield rec


def hex_ident(traj_id: str) -> str:
    """A deterministic 24-bit hex ident for a trajectory id (BLAKE2b of the id)."""
    return hashlib.blake2b(str(traj_id).encode(), digest_size=3).hexdigest().upper()


def hex_idents(traj_ids: Iterable[str]) -> dict[str, str]:
    """:func:`hex_ident` for each id, collisions resolved by counting up in sorted id order."""
    out, used = {}, set()
    for tid in sorted(set(map(str, traj_ids))):
        code = int(hex_ident(tid), 16)
        while f"{code:06X}" in used:
            code = (code + 1) % 0x1000000
        out[tid] = f"{code:06X}"
        used.add(out[tid])
    return out


def callsign(flight_id: str) -> str:
    """Up to 8 upper-case letters, digits and spaces, as ADS-B identification allows."""
    s = "".join(c for c in str(flight_id).upper() if c in CALLSIGN and c != " ")
    return (s[-8:] or "UAV")


def _stamp(ts: float) -> tuple[str, str]:
    dt = datetime.fromtimestamp(round(ts, 3), tz=UTC)
    return dt.strftime("%Y/%m/%d"), dt.strftime("%H:%M:%S.") + f"{dt.microsecond // 1000:03d}"


DEFAULT_BASE = datetime(2026, 1, 1, tzinfo=UTC)


def to_sbs(df: pd.DataFrame, base: datetime = DEFAULT_BASE, callsign_every: int = 10) -> Iterator[str]:
    """SBS lines (without line ends) for a tidy trajectory table, in time order.

    ``t`` (s) counts from ``base``; one ``MSG,3`` per report (altitude in whole
    feet, positions to 6 decimals as readsb writes them) and a ``MSG,1`` with the
    callsign (from ``flight_id``) before a trajectory's first report and then
    every ``callsign_every`` reports. Hex idents: :func:`hex_idents` of ``traj_id``.
    A table with ``speed_ms`` (ground speed) also gets a ``MSG,4`` after each report with a finite one
    (knots; ``track_deg`` and ``vrate_ms`` too where it has them), as a receiver writes velocity messages.
    """
    idents = hex_idents(df["traj_id"].unique())
    t0 = base.timestamp()
    order = df.sort_values("t", kind="stable")
    seen: Counter = Counter()
    nan = np.full(len(order), np.nan)
    speed, track, vrate = (order[c].to_numpy(float) if c in order else nan for c in ("speed_ms", "track_deg",
                                                                                     "vrate_ms"))
    for tid, fid, t, lat, lon, alt, gs, trk, vr in zip(order.traj_id.astype(str), order.flight_id.astype(str),
                                                       order.t.to_numpy(float), order.lat.to_numpy(float),
                                                       order.lon.to_numpy(float), order.alt.to_numpy(float),
                                                       speed, track, vrate):
        d, c = _stamp(t0 + t)
        ident = idents[tid]
        head = f"1,1,{ident},1,{d},{c},{d},{c}"
        if seen[tid] % callsign_every == 0:
            yield f"MSG,1,{head},{callsign(fid)},,,,,,,,,,,0"
        seen[tid] += 1
        if math.isfinite(alt) and math.isfinite(lat) and math.isfinite(lon):
            yield f"MSG,3,{head},,{round(alt / FEET)},,,{lat:.6f},{lon:.6f},,,0,0,0,0"
        if math.isfinite(gs):
            heading = f"{trk:.1f}" if math.isfinite(trk) else ""
            climb = str(round(vr / FPM)) if math.isfinite(vr) else ""
            yield f"MSG,4,{head},,,{gs / KNOT:.1f},{heading},,,{climb},,0,0,0,0"


def write_sbs(df: pd.DataFrame, path, base: datetime = DEFAULT_BASE) -> int:
    """Write :func:`to_sbs` lines to ``path`` with ``\\r\\n`` ends (its folder made first; written whole or
    not at all); returns the number of lines."""
    lines = [line + "\r\n" for line in to_sbs(df, base)]
    paths.write_atomic(Path(path), lambda tmp: _write(tmp, lines))
    return len(lines)


def _write(path: Path, lines) -> None:
    with open(path, "w", newline="") as f:
        f.writelines(lines)


__all__ = [
    "DEFAULT_BASE",
    "FEET",
    "Callsign",
    "Velocity",
    "Parser",
    "Position",
    "Zone",
    "callsign",
    "hex_ident",
    "hex_idents",
    "parse",
    "to_sbs",
    "write_sbs",
]
