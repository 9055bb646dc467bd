"""Sources: a recorded file replayed at its own pace (or as fast as possible), and a TCP client.

Neither decodes anything beyond what it must: :func:`tcp_lines` yields raw
lines (bytes) for :mod:`.sbs` to parse; :func:`replay` yields report records,
parsed from SBS text or converted from a CSV in the project's schema, paced by
their own timestamps when ``speed`` is given. Both stop at the end of the input.
"""
from __future__ import annotations

import logging
import random
import socket
import time
from collections import Counter
from collections.abc import Iterable, Iterator
from datetime import datetime
from pathlib import Path

from ..core.errors import ConfigError, FeedLost
from ..data import hints, sources
from .sbs import DEFAULT_BASE, Callsign, Position, callsign, hex_idents, parse

log = logging.getLogger(__name__)


SBS_RECORDS = (b"MSG", b"SEL", b"ID", b"AIR", b"STA", b"CLK")
BOM = b"\xef\xbb\xbf"


def is_sbs(path, look: int = 50) -> bool:
    """True if one of the first ``look`` non-empty lines of ``path`` is an SBS record (so a capture that
    starts mid-line, a comment or a byte-order mark does not make it a CSV), False otherwise (a CSV)."""
    with open(path, "rb") as f:
        for line in _lines(f):
            if look <= 0:
                break
            if line.strip():
                look -= 1
                if line.split(b",", 1)[0].strip() in SBS_RECORDS:
                    return True
    return False


def _split(data: bytes) -> list[bytes]:
    """``data`` cut at LF, CRLF or a CR alone (the last piece: what follows the last line end)."""
    return data.replace(b"\r\n", b"\n").replace(b"\r", b"\n").split(b"\n")


SBS_FIELDS = 22      # an SBS line as readsb and dump1090 write it


def complete(piece: bytes) -> bool:
    """Whether what follows a stream's last line end is a whole line (an SBS line of all its fields, or not
    SBS at all): a capture cut mid-line ends in a piece whose last field may be cut short."""
    return not piece.startswith(b"MSG") or piece.count(b",") >= SBS_FIELDS - 1


def _lines(chunks: Iterable[bytes], counts: Counter | None = None) -> Iterator[bytes]:
    """Lines of a byte stream whose lines end in LF, CRLF or CR alone (a leading BOM dropped). A last piece
    with no line end that is not a whole line is counted in ``counts`` as ``truncated``, not passed on."""
    first, rest = True, b""
    for chunk in chunks:
        if first:
            chunk, first = chunk.removeprefix(BOM), False
        pieces = _split(rest + chunk)
        rest = pieces.pop()
        yield from pieces
    if rest.strip():
        if complete(rest.strip()):
            yield rest
        elif counts is not None:
            counts["truncated"] += 1


def csv_records(path, base: datetime = DEFAULT_BASE, time_unit: str = "s") -> Iterator[Position | Callsign]:
    """Reports of a tidy-schema CSV (read with :func:`rlstm_utils.data.sources.read_csv`, ``t`` in ``time_unit``)
    in time order, ``t`` counted from ``base``, hex idents from ``traj_id`` as :func:`.sbs.to_sbs` assigns them."""
    df = sources.read_csv(path, time_unit=time_unit)
    hints.unit_hints(df, time_unit=time_unit)   # logged: milliseconds read as seconds, feet as metres, ...
    df = df.sort_values("t", kind="stable")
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


MAX_STEP_S = 60.0    # feed seconds: the longest one record may hold a paced replay back


def paced(records: Iterable, speed: float | None, sleep=time.sleep, clock=time.monotonic,
          max_step_s: float = MAX_STEP_S, deadline: float | None = None) -> Iterator:
    """Pass ``records`` on no faster than their own timestamps allow, ``speed`` times real time
    (None: as fast as possible). Time only moves forward: late records go out at once. A record more
    than ``max_step_s`` away from the latest time so far (a stamp a day ahead, two recordings back to back)
    holds the replay back ``max_step_s`` at most and starts the count afresh: one bad stamp never stalls it.
    Ends at ``deadline`` (``clock()``), even in the middle of a wait."""
    if not speed:
        yield from records
        return
    start = latest = None
    ahead = 0.0                                # feed seconds the replay has advanced
    for rec in records:
        if start is None:
            start, latest = clock(), rec.t
        step = rec.t - latest
        if abs(step) > max_step_s:             # a jump either way (or a stray stamp)
            ahead, latest = ahead + (max_step_s if step > 0 else 0.0), rec.t
        elif step > 0:
            ahead, latest = ahead + step, rec.t
        wait = ahead / speed - (clock() - start)
        if deadline is not None and clock() + max(wait, 0.0) >= deadline:
            sleep(max(deadline - clock(), 0.0))
            return
        if wait > 0:
            sleep(wait)
        yield rec


def replay(path, speed: float | None = None, counts: Counter | None = None,
           base: datetime = DEFAULT_BASE, time_unit: str = "s",
           deadline: float | None = None, zone: str | None = None) -> Iterator[Position | Callsign]:
    """Records of an SBS text file or a tidy-schema CSV (its ``t`` in ``time_unit``), paced by ``speed``
    (None: as fast as possible) until ``deadline`` (``time.monotonic()``) if it is given. ``zone``: the
    time zone of an SBS file's stamps (None: UTC).

    Lines of an SBS file that cannot be used are counted in ``counts`` by kind.
    """
    path = Path(path)
    if is_sbs(path):
        def lines():
            with open(path, "rb") as f:
                yield from _lines(f, counts)
        records = parse(lines(), counts, zone)
    else:
        records = csv_records(path, base, time_unit)
    yield from paced(records, speed, deadline=deadline)


MAX_LINE = 4096      # bytes; an SBS line is about 150: a longer one is no SBS and is dropped as too_long


class Lines:
    """Cuts a byte stream arriving in chunks into lines (LF, CRLF or CR alone). A line longer than
    ``MAX_LINE`` is dropped and counted as ``too_long`` (it is never held in memory whole); :meth:`end`
    passes on the piece after the last line end when it is a whole line, else counts it as ``truncated``."""

    unit = "line"

    def __init__(self, counts: Counter):
        self.counts, self.rest, self.long = counts, b"", False
        self.whole = 0                        # whole lines passed on (a heartbeat's empty line excluded)

    def feed(self, chunk: bytes) -> list[bytes]:
        pieces = _split(self.rest + chunk)
        self.rest = pieces.pop()
        if self.long and pieces:              # the end of a line already counted as too long
            pieces.pop(0)
            self.long = False
        if len(self.rest) > MAX_LINE:
            if not self.long:
                self.counts["too_long"] += 1
            self.rest, self.long = b"", True
        out = [p for p in pieces if len(p) <= MAX_LINE]
        if len(out) < len(pieces):
            self.counts["too_long"] += len(pieces) - len(out)
        self.whole += sum(1 for p in out if p.strip())
        return out

    def end(self) -> list[bytes]:
        rest, self.rest, self.long = self.rest.strip(), b"", False
        if not rest:
            return []
        if complete(rest):
            self.whole += 1
            return [rest]
        self.counts["truncated"] += 1          # a line cut off by the close or the drop: counted, never parsed
        return []


def backoff_wait(backoff: float, failures: int, cap: float = 60.0, rng=random.random) -> float:
    """Seconds to wait before the next attempt after ``failures`` failed attempts in a row: ``backoff``
    times 2 ** failures, at most ``cap``, times a random factor in [0.5, 1) (jitter: many clients of one
    receiver do not come back in step)."""
    return min(backoff * 2.0 ** min(failures, 64), cap) * (0.5 + 0.5 * rng())      # 2 ** 1024 overflows


def tcp_lines(host: str, port: int, reconnect: int = 0, backoff: float = 1.0, deadline: float | None = None,
              timeout: float = 1.0, events: Counter | None = None, idle_timeout: float = 15.0,
              counts: Counter | None = None, cutter=Lines) -> Iterator[bytes]:
    """Lines from a TCP server (e.g. dump1090/readsb SBS output on port 30003); with another ``cutter`` (a class
    like :class:`Lines`: ``cutter(counts)`` with ``feed(chunk)``, ``end()``, ``whole`` and ``unit``), what it cuts
    the stream into (:class:`.beast.Cutter`: a receiver's Beast output, port 30005, as decoded messages).

    When the peer closes the connection, or it delivers nothing for ``idle_timeout`` seconds (a half-open
    connection: the peer stopped sending but never closed; counted as ``idle_drops``), it tries again if
    ``reconnect`` > 0, waiting :func:`backoff_wait` (``backoff`` doubling per failed attempt in a row, at
    most 60 s, with jitter), and gives up after ``reconnect`` failed attempts in a row. An attempt fails if
    it cannot connect or its connection delivers not one whole line (a server that accepts and closes at
    once, or sends half a line, never resets the count). Giving up after a whole line came is
    :class:`~rlstm_utils.core.errors.FeedLost`; if none ever came, ``ConnectionError``. Ends normally at
    ``deadline`` (``time.monotonic()``) only; while the peer is silent an empty line comes out every
    ``timeout`` seconds so the caller can keep time. Lines cut short or too long are counted in ``counts``.
    """
    events = Counter() if events is None else events
    counts = Counter() if counts is None else counts      # lines skipped here: truncated, too_long
    failures, lines_in = 0, 0
    while deadline is None or time.monotonic() < deadline:
        cut = cutter(counts)
        try:
            with socket.create_connection((host, port), timeout=timeout) as sock:
                events["connected"] += 1
                log.info("connected to %s:%d", host, port)
                last = time.monotonic()
                while deadline is None or time.monotonic() < deadline:
                    try:
                        chunk = sock.recv(65536)
                    except TimeoutError:
                        if time.monotonic() - last >= idle_timeout:
                            events["idle_drops"] += 1
                            log.warning("%s:%d sent nothing for %g s: dropping the connection", host, port,
                                        idle_timeout)
                            break
                        yield b""
                        continue
                    if not chunk:
                        log.info("%s:%d closed the connection", host, port)
                        break
                    last = time.monotonic()
                    yield from cut.feed(chunk)
                yield from cut.end()
        except OSError as exc:
            log.warning("connection to %s:%d failed: %s", host, port, exc)
        lines_in += cut.whole
        failures = 0 if cut.whole else failures + 1
        if (deadline is not None and time.monotonic() >= deadline) or not reconnect or failures >= reconnect:
            break
        wait = backoff_wait(backoff, failures)
        if deadline is not None:
            wait = min(wait, max(deadline - time.monotonic(), 0.0))
        events["reconnects"] += 1
        log.info("reconnecting in %.1f s", wait)
        time.sleep(wait)
    if not events["connected"]:
        raise ConnectionError(f"could not connect to {host}:{port}")
    if deadline is not None and time.monotonic() >= deadline:
        return                                            # the deadline: a normal end
    tries = f"{failures} failed attempt{'s' * (failures != 1)} in a row" if reconnect else "no --reconnect"
    if not lines_in:
        raise ConnectionError(f"{host}:{port} accepted {events['connected']} connection(s) but sent not one "
                              f"whole {cut.unit} ({tries})")
    raise FeedLost(f"feed {host}:{port} lost after {lines_in:,} {cut.unit}s ({tries})")


def cutter(kind: str, ref: tuple[float, float] | None = None):
    """What :func:`tcp_lines` cuts a receiver's stream into: ``"sbs"`` lines, or ``"beast"`` decoded messages
    (:class:`.beast.Cutter`; ``ref``, the receiver's site, for surface positions)."""
    if kind == "sbs":
        return Lines
    from . import beast

    return lambda counts: beast.Cutter(counts, ref=ref)


def parse_hostport(text: str, default_port: int = 30003, option: str = "--sbs", lowest: int = 1) -> tuple[str, int]:
    """``"host:port"``, ``"host"``, ``"[v6addr]:port"`` or a bare IPv6 address -> (host, port); a port
    that is not a number in ``lowest``..65535 is a :class:`~rlstm_utils.core.errors.ConfigError` naming ``option``
    (``follow --web`` takes port 0: one the system chooses)."""
    text = text.strip()
    if text.startswith("["):                          # [::1]:30003
        host, _, rest = text[1:].partition("]")
        port = rest[1:] if rest.startswith(":") else rest
    elif text.count(":") == 1:
        host, _, port = text.partition(":")
    else:                                             # a host name, or an IPv6 address without a port
        host, port = text, ""
    if port and not (port.isdigit() and lowest <= int(port) <= 65535):
        raise ConfigError(f"{option} {text!r}: the port must be a number in {lowest}..65535, not {port!r} "
                          f"(write HOST:PORT, or [IPv6]:PORT)")
    return host or "127.0.0.1", int(port) if port else default_port


__all__ = ["Lines", "backoff_wait", "csv_records", "cutter", "is_sbs", "paced", "parse_hostport", "replay", "tcp_lines"]
