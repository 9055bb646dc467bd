"""Beast binary, a receiver's native output (dump1090 / readsb port 30005): frames, decoded with pyModeS.

A Beast stream is records ``0x1a <type> <6-byte 12 MHz timestamp> <signal byte> <frame>``, type ``'1'`` (a
2-byte Mode A/C reply), ``'2'`` (a 7-byte Mode S frame) or ``'3'`` (14 bytes), with every ``0x1a`` in the body
doubled. :class:`Frames` cuts a byte stream into records (bytes before the next ``0x1a <type>`` that belong to
no record are counted ``beast_garbled``, and the cut resynchronises); :class:`Decoder` turns ADS-B frames
(downlink formats 17 and 18) into the same messages as SBS -- :class:`~.sbs.Position`, :class:`~.sbs.Velocity`,
:class:`~.sbs.Callsign` -- and counts what it drops, as :class:`~.sbs.Parser` does:

=================== ======================================================================
``bad_crc``         an ADS-B frame whose parity does not check (a corrupted reception)
``other_format``    a frame that is not ADS-B (Mode A/C, surveillance replies, TIS-B, ...)
``other_type``      ADS-B, but not position, velocity or identification (status, operation)
``no_position_fix`` a position frame before its track has a fix (an even and an odd frame
                    within ``PAIR_S``; surface frames also need ``ref``, the receiver's site)
``bad_position``    a locally decoded position more than ``LOCAL_KM`` from the last fix
=================== ======================================================================

Positions are decoded as readsb does: the first fix of an aircraft globally from an even and an odd frame at
most ``PAIR_S`` apart, every later one locally against its last fix. Times: a live receiver's Beast timestamp
is a free-running counter, so each message is stamped with the time it was read (``clock="wall"``, as dump1090
stamps its SBS lines), or with the counter anchored at the first frame (``clock="receiver"``: the frames'
own spacing, for recorded frames).
"""
from __future__ import annotations

import time
from collections import Counter

from .sbs import Callsign, Position, Velocity

TICKS_S = 12e6            # Beast timestamps count a 12 MHz clock
SIZES = {0x31: 2, 0x32: 7, 0x33: 14}     # record type -> frame bytes
PAIR_S = 10.0             # an even and an odd position frame this close in time give a global fix
LOCAL_KM = 180.0          # a local decode is unambiguous within half a CPR zone (~180 NM airborne): be stricter
FT, KT, FPM = 0.3048, 0.514444, 0.00508


class Frames:
    """Cuts a Beast byte stream arriving in chunks into ``(ticks, signal, frame)`` records."""

    def __init__(self, counts: Counter):
        self.counts, self.buf = counts, bytearray()
        self.whole = 0                     # records passed on
        self.junk = False                  # inside a run of garbage (counted once, however it is chunked)

    def feed(self, chunk: bytes) -> list[tuple[int, int, bytes]]:
        buf, out, i = self.buf, [], 0
        buf += chunk
        n = len(buf)
        while True:
            start = buf.find(0x1A, i)
            if start < 0:
                if n > i:
                    self._garbage()
                i = n
                break
            if start > i:                                   # bytes that belong to no record
                self._garbage()
            if start + 1 >= n:
                i = start
                break
            size = SIZES.get(buf[start + 1])
            if size is None:                                # 0x1a then no record type: resynchronise
                self._garbage()
                i = start + 1
                continue
            body, j = bytearray(), start + 2
            while len(body) < 7 + size and j < n:           # unescape: 0x1a 0x1a is one 0x1a
                b = buf[j]
                if b == 0x1A:
                    if j + 1 >= n:
                        break
                    if buf[j + 1] != 0x1A:                  # a record cut short by the next one
                        break
                    j += 1
                body.append(b)
                j += 1
            if len(body) < 7 + size:
                if j >= n - 1:                              # the rest has not arrived yet
                    i = start
                    break
                self._garbage()                             # cut short: drop it, go on at the next 0x1a
                i = j
                continue
            out.append((int.from_bytes(body[:6], "big"), body[6], bytes(body[7:])))
            self.junk = False
            i = j
        del buf[:i]
        self.whole += len(out)
        return out

    def _garbage(self) -> None:
        if not self.junk:
            self.counts["beast_garbled"] += 1
            self.junk = True

    def end(self) -> list:
        if self.buf:
            self.counts["truncated"] += 1
        self.buf = bytearray()
        return []


class Decoder:
    """ADS-B frames to :mod:`.sbs` messages (see the module docstring). ``ref``: the receiver's site (lat, lon),
    needed for surface positions and used for none other."""

    def __init__(self, counts: Counter, ref: tuple[float, float] | None = None):
        import pyModeS

        self.pms, self.counts, self.ref = pyModeS, counts, ref
        self.cpr: dict[tuple, list] = {}           # (hex, surface) -> [(msg, t) even, (msg, t) odd]
        self.fix: dict[str, tuple[float, float]] = {}

    def decode(self, frame: bytes, t: float):
        """The message of one frame received at UNIX time ``t``, or None (counted)."""
        pms, msg = self.pms, frame.hex().upper()
        if len(frame) != 14 or pms.df(msg) not in (17, 18):
            self.counts["other_format"] += 1
            return None
        if pms.crc(msg) != 0:
            self.counts["bad_crc"] += 1
            return None
        ident, tc = pms.icao(msg), pms.adsb.typecode(msg)
        if 1 <= tc <= 4:
            return Callsign(ident, t, pms.adsb.callsign(msg).rstrip("_ ").strip())
        if tc == 19:
            v = pms.adsb.velocity(msg)
            if v is None or v[0] is None:
                self.counts["no_velocity"] += 1
                return None
            vrate = float("nan") if v[2] is None else v[2] * FPM
            return Velocity(ident, t, v[0] * KT, float("nan") if v[1] is None else v[1], vrate)
        if 5 <= tc <= 8 or 9 <= tc <= 18 or 20 <= tc <= 22:
            return self._position(msg, ident, tc, t)
        self.counts["other_type"] += 1
        return None

    def _position(self, msg: str, ident: str, tc: int, t: float):
        pms, surface = self.pms, tc <= 8
        pair = self.cpr.setdefault((ident, surface), [None, None])     # never a surface frame with an airborne one
        pair[pms.adsb.oe_flag(msg)] = (msg, t)
        last = self.fix.get(ident)
        if last is not None:
            pos = (pms.adsb.surface_position_with_ref(msg, *last) if surface
                   else pms.adsb.airborne_position_with_ref(msg, *last))
            if pos is None or pos[0] is None or _km(pos, last) > LOCAL_KM:
                self.counts["bad_position"] += 1
                return None
        else:
            even, odd = pair
            if even is None or odd is None or abs(even[1] - odd[1]) > PAIR_S or (surface and self.ref is None):
                self.counts["no_position_fix"] += 1
                return None
            pos = (pms.adsb.surface_position(even[0], odd[0], even[1], odd[1], *self.ref) if surface
                   else pms.adsb.airborne_position(even[0], odd[0], even[1], odd[1]))
            if pos is None or pos[0] is None:
                self.counts["no_position_fix"] += 1
                return None
        self.fix[ident] = (float(pos[0]), float(pos[1]))
        alt = 0.0 if surface else pms.adsb.altitude(msg)
        if alt is None:
            self.counts["no_altitude"] += 1
            return None
        return Position(ident, t, float(pos[0]), float(pos[1]), float(alt) * FT)


def _km(a, b) -> float:
    import math

    dlat = math.radians(b[0] - a[0])
    dlon = math.radians(b[1] - a[1]) * math.cos(math.radians(0.5 * (a[0] + b[0])))
    return 6371.0 * math.hypot(dlat, dlon)


class Cutter:
    """A Beast byte stream to decoded messages, for :func:`~.feed.tcp_stream`: ``whole`` counts the records read.
    ``clock``: ``"wall"`` (each message stamped with the time it was read) or ``"receiver"`` (the Beast
    counter, anchored to the wall clock at the first record)."""

    unit = "Beast record"

    def __init__(self, counts: Counter, clock: str = "wall", ref: tuple[float, float] | None = None):
        if clock not in ("wall", "receiver"):
            raise ValueError(f"clock must be 'wall' or 'receiver', not {clock!r}")
        self.frames, self.decoder, self.clock = Frames(counts), Decoder(counts, ref), clock
        self.anchor: tuple[int, float] | None = None

    @property
    def whole(self) -> int:
        return self.frames.whole

    def _time(self, ticks: int) -> float:
        now = time.time()
        if self.clock == "wall":
            return now
        if self.anchor is None:
            self.anchor = (ticks, now)
        return self.anchor[1] + ((ticks - self.anchor[0]) % (1 << 48)) / TICKS_S

    def feed(self, chunk: bytes) -> list:
        out = []
        for ticks, _, frame in self.frames.feed(chunk):
            msg = self.decoder.decode(frame, self._time(ticks))
            if msg is not None:
                out.append(msg)
        return out

    def end(self) -> list:
        return self.frames.end()


__all__ = ["Cutter", "Decoder", "Frames"]
