"""Sources: a recorded file replayed at its own pace (or as fast as possible), and a TCP client.

Neither decodes anything beyond what it must: :func:`tcp_lines` yields raw
lines (bytes) for :mod:`.sbs` to parse; :func:`replay` yields report records,
parsed from SBS text or converted from a CSV in the project's schema, paced by
their own timestamps when ``speed`` is given. Both stop at the end of the input.
"""
from __future__ import annotations

import logging
import socket
import time
from collections import Counter
from collections.abc import Iterable, Iterator
from datetime import datetime
from pathlib import Path

from .. import sources
from .sbs import DEFAULT_BASE, Callsign, Position, callsign, hex_idents, parse

log = logging.getLogger(__name__)


def is_sbs(path) -> bool:
    """True if the first non-empty line of ``path`` is an SBS record, False for anything else (CSV)."""
    with open(path, "rb") as f:
        for line in f:
            if line.strip():
                return line.split(b",", 1)[0].strip() in (b"MSG", b"SEL", b"ID", b"AIR", b"STA", b"CLK")
    return False


def csv_records(path, base: datetime = DEFAULT_BASE) -> Iterator[Position | Callsign]:
    """Reports of a tidy-schema CSV (read with :func:`rlstm_utils.sources.read_csv`) in time order,
    ``t`` counted from ``base``, hex idents from ``traj_id`` as :func:`.sbs.to_sbs` assigns them."""
    df = sources.read_csv(path).sort_values("t", kind="stable")
    idents = hex_idents(df.traj_id.unique())
    t0 = base.timestamp()
    named = set()
    for tid, fid, t, lat, lon, alt in zip(df.traj_id, df.flight_id, df.t.to_numpy(float) + t0,
                                          df.lat.to_numpy(float), df.lon.to_numpy(float),
                                          df.alt.to_numpy(float)):
        if tid not in named:
            named.add(tid)
            yield Callsign(idents[tid], t, callsign(fid))
        yield Position(idents[tid], t, lat, lon, alt)


def paced(records: Iterable, speed: float | None, sleep=time.sleep, clock=time.monotonic) -> Iterator:
    """Pass ``records`` on no faster than their own timestamps allow, ``speed`` times real time
    (None: as fast as possible). Time only moves forward: late records go out at once."""
    if not speed:
        yield from records
        return
    start = feed0 = None
    for rec in records:
        if start is None:
            start, feed0 = clock(), rec.t
        wait = (rec.t - feed0) / speed - (clock() - start)
        if wait > 0:
            sleep(wait)
        yield rec


def replay(path, speed: float | None = None, counts: Counter | None = None,
           base: datetime = DEFAULT_BASE) -> Iterator[Position | Callsign]:
    """Records of an SBS text file or a tidy-schema CSV, paced by ``speed`` (None: as fast as possible).

    Lines of an SBS file that cannot be used are counted in ``counts`` by kind.
    """
    path = Path(path)
    if is_sbs(path):
        def lines():
            with open(path, "rb") as f:
                yield from f
        records = parse(lines(), counts)
    else:
        records = csv_records(path, base)
    yield from paced(records, speed)


def tcp_lines(host: str, port: int, reconnect: int = 0, backoff: float = 1.0, deadline: float | None = None,
              timeout: float = 1.0, events: Counter | None = None) -> Iterator[bytes]:
    """Lines from a TCP server (e.g. dump1090/readsb SBS output on port 30003).

    Ends when the peer closes the connection -- unless ``reconnect`` > 0: then it
    tries again, waiting ``backoff``, 2 ``backoff``, 4 ``backoff``, ... (at most
    60 s), and gives up after ``reconnect`` failed attempts in a row (an attempt
    fails if it cannot connect or delivers no data). Also ends at ``deadline`` (``time.monotonic()``); while
    the peer is silent an empty line comes out every ``timeout`` seconds so the
    caller can keep time. Raises ``ConnectionError`` if no connection was ever made.
    """
    events = Counter() if events is None else events
    failures, ever = 0, False
    while deadline is None or time.monotonic() < deadline:
        got = False
        try:
            with socket.create_connection((host, port), timeout=timeout) as sock:
                ever = True
                events["connected"] += 1
                log.info("connected to %s:%d", host, port)
                rest = b""
                while deadline is None or time.monotonic() < deadline:
                    try:
                        chunk = sock.recv(65536)
                    except TimeoutError:
                        yield b""
                        continue
                    if not chunk:
                        break
                    got = True
                    lines = (rest + chunk).split(b"\n")
                    rest = lines.pop()[-4096:]
                    yield from lines
                else:
                    return
            log.info("%s:%d closed the connection", host, port)
        except OSError as exc:
            log.warning("connection to %s:%d failed: %s", host, port, exc)
        failures = 0 if got else failures + 1
        if not reconnect or failures >= reconnect:
            break
        wait = min(backoff * 2 ** failures, 60.0)
        if deadline is not None:
            wait = min(wait, max(deadline - time.monotonic(), 0.0))
        events["reconnects"] += 1
        log.info("reconnecting in %.1f s", wait)
        time.sleep(wait)
    if not ever:
        raise ConnectionError(f"could not connect to {host}:{port}")


def parse_hostport(text: str, default_port: int = 30003) -> tuple[str, int]:
    """``"host:port"`` (or ``"host"``) -> (host, port)."""
    host, _, port = text.rpartition(":") if ":" in text else (text, "", "")
    return host or "127.0.0.1", int(port) if port else default_port


__all__ = ["csv_records", "is_sbs", "paced", "parse_hostport", "replay", "tcp_lines"]
