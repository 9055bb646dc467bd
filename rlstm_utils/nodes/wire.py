"""What travels on the broker: one message per batch and block, and alert records, as JSON.

A batch message holds the batch's boundary (``end``, feed seconds; null in a ``last`` message when no
batch was open at the end of the input, e.g. after the live flush of the last one), the router's feed clock when it
closed it (``clock``), its sequence number ``n`` (1, 2, ... over the feed), ``last`` (the end of the
input) and its records in feed order, each a list: ``["p", hex, t, lat, lon, alt]`` (a position),
``["v", hex, t, speed, track, vrate]`` (a velocity), ``["c", hex, t, callsign]``. Floats are written
as Python's ``repr``, so they come back as the same bits.
"""
from __future__ import annotations

import json
import math

from ..feeds.sbs import Callsign, Position, Velocity

KINDS = {Position: "p", Velocity: "v", Callsign: "c"}
TYPES = {v: k for k, v in KINDS.items()}


def _num(x: float):
    return x if math.isfinite(x) else None      # JSON has no NaN: a missing vertical rate travels as null


def encode_batch(end: float, clock: float, n: int, records, last: bool = False) -> bytes:
    rows = [[KINDS[type(r)], *(_num(v) if isinstance(v, float) else v for v in r)] for r in records]
    return json.dumps({"end": end, "clock": clock, "n": n, "last": last, "records": rows},
                      separators=(",", ":")).encode()


def _record(row: list):
    """One record of a batch, every field of the type its record has (a number where a number belongs)."""
    kind = TYPES[row[0]]
    values = [float("nan") if v is None else v for v in row[1:]]
    if len(values) != len(kind._fields):
        raise ValueError(f"{len(values)} fields for a {kind.__name__}")
    for name, v in zip(kind._fields, values):
        want = str if name in ("hex", "callsign") else float
        if want is float and isinstance(v, int) and not isinstance(v, bool):
            continue
        if not isinstance(v, want):
            raise TypeError(f"{kind.__name__}.{name} is {v!r}")
    return kind(*values)


def decode_batch(data: bytes) -> dict:
    """The batch as a dict, its ``records`` as :mod:`.sbs` records; a message that is none (a field of another
    type included) is a ValueError."""
    try:
        msg = json.loads(data)
        msg["records"] = [_record(r) for r in msg["records"]]
        msg["end"], msg["n"] = None if msg["end"] is None else float(msg["end"]), int(msg["n"])
    except (ValueError, KeyError, TypeError, IndexError) as exc:
        raise ValueError(f"not a batch message ({type(exc).__name__}: {exc})") from None
    return msg


def encode_alert(record: dict) -> bytes:
    return json.dumps(record).encode()


def alert_key(record: dict) -> str:
    """What makes an alert record unique: its alert id, state and time (the broker's de-duplication id)."""
    return f"{record['id']}/{record['state']}/{record['t']}"


__all__ = ["alert_key", "decode_batch", "encode_alert", "encode_batch"]
