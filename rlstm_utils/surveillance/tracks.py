"""Tracks: one per hex ident, cleaned online, kept in fixed-size numpy ring buffers.

Each incoming report is judged against its track with the rules of
:mod:`rlstm_utils.data.cleaning` and the thresholds of its ``CleaningConfig``:

================ ===============================================================
rule             online form
================ ===============================================================
missing          NaN time or position: skipped
non_finite       an infinite time or position: skipped
out_of_range     \\|lat\\| > 90, \\|lon\\| > 180 or alt < -500 m: skipped
duplicate_time   same time as the latest report received for the ident, or the same
                 position again within the receive-time jitter (one frame received
                 twice): skipped
backwards_time   older than the latest report received: skipped
frozen_position  position repeated unchanged while the aircraft reports a ground
                 speed (``MSG,4``) above ``hover_speed_ms``, or sooner than its own
                 speed on arriving there lets it stop (``max_decel_ms2``), or held
                 longer than ``max_hover_s`` (``cleaning.frozen``): skipped, the
                 track marked ``frozen`` until a report is trusted again. Any other
                 repeat is a hover: kept (a hovering UAV is a track, and probed)
spike            not within reach of the last kept point (``cleaning.within_reach``:
                 the track's speed limit -- ``max_speed_ms``, or 1.5 x its own
                 speed or its reported ground speed (``MSG,4``) if faster -- and
                 ``max_vrate_ms``, allowing quantisation and receive-time jitter):
                 skipped (after 3 in a row the track restarts from the new point,
                 at the speed of those reports, so one bad first fix cannot block
                 a track and a fast manned aircraft is followed after 3 reports)
gap              silence > ``max_gap_s``: the track restarts (its window never
                 spans a gap), as ``split_gaps`` cuts a trajectory; if the reports
                 in between were refused as spikes, at the speed they showed (an
                 airliner reporting every 10 s, its second report a "spike" at the
                 UAV limit, would otherwise restart and spike in turn for ever)
================ ===============================================================

Memory is bounded: a track silent for ``expire_s`` of feed time is dropped,
and at most ``max_tracks`` exist (the longest-silent one makes room).

Sub-airspaces (the paper's g): square cells of ``grid_m`` metres on a local
plane around a fixed origin, each with its ADS-B
ground station at the cell centre. The plane uses the local WGS84 metres per
degree at each point's latitude; its shear grows with the distance east or west
of the origin (7 % on a 122 m diagonal at 1,000 km), so a pair's separation is
measured in the frame local to the pair (:meth:`Grid.local`), exact to a
millimetre wherever the pair is. The origin is given
(``follow --origin``) or taken from the first *confirmed* track -- the first kept
report of the first track to keep ``confirm_points`` reports -- so one bogus
report, however far away, never moves the plane; until then nothing is probed.
"""
from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from ..core.settings import check, setting
from ..core.validate import Rule
from ..data.cleaning import TIME_JITTER_S, CleaningConfig, frozen, speed_limit, within_reach
from ..feeds.sbs import Position

log = logging.getLogger(__name__)

FAR_KM = 200.0      # reports further from the plane's origin are kept, counted and warned about


def metres_per_degree(lat):
    """WGS84 metres per degree of latitude and of longitude at ``lat`` (series form).

    >>> [round(float(v)) for v in metres_per_degree(36.0)]
    [110959, 90164]
    """
    if isinstance(lat, float):                 # one report's: math's cosine (NumPy's within an ulp), 10x faster
        p, cos = math.radians(lat), math.cos
    else:
        p, cos = np.radians(np.asarray(lat, float)), np.cos
    north = 111132.92 - 559.82 * cos(2 * p) + 1.175 * cos(4 * p) - 0.0023 * cos(6 * p)
    east = 111412.84 * cos(p) - 93.5 * cos(3 * p) + 0.118 * cos(5 * p)
    return north, east


class Grid:
    """Sub-airspaces: cells of ``g_m`` metres on the local plane at ``origin`` (lat, lon)."""

    def __init__(self, g_m: float = 2000.0, origin: tuple[float, float] | None = None):
        if g_m <= 0:
            raise ValueError(f"grid size must be positive, not {g_m}")
        self.g_m = float(g_m)
        self.origin = origin

    def xy(self, lat, lon) -> tuple[np.ndarray, np.ndarray]:
        """Metres east and north of the origin."""
        lat0, lon0 = self.origin
        ky, _ = metres_per_degree(lat0)
        _, kx = metres_per_degree(lat)
        dlon = (np.asarray(lon, float) - lon0 + 180.0) % 360.0 - 180.0
        return dlon * kx, (np.asarray(lat, float) - lat0) * ky

    def latlon(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Inverse of :meth:`xy`."""
        lat0, lon0 = self.origin
        ky, _ = metres_per_degree(lat0)
        lat = lat0 + np.asarray(y, float) / ky
        return lat, lon0 + np.asarray(x, float) / metres_per_degree(lat)[1]

    def local(self, x, y, dx, dy) -> tuple[np.ndarray, np.ndarray]:
        """A small plane displacement ``(dx, dy)`` at plane point ``(x, y)``, as metres east and north in the
        frame local to that point (its own metres per degree): the plane's shear taken out.

        The plane is :math:`x = \\Delta\\lambda\\, k_x(\\varphi)`, :math:`y = \\Delta\\varphi\\, k_y(\\varphi_0)`, so
        a step there is :math:`dE = dx - \\Delta\\lambda\\, k_x'(\\varphi)\\, dy / k_y(\\varphi_0)` east and
        :math:`dN = dy\\, k_y(\\varphi) / k_y(\\varphi_0)` north -- the identity at the origin, a shear growing
        with the distance east or west of it (16 % at 1,000 km at 46 N). Evaluated at a pair's midpoint it
        gives the pair's separation to well under a millimetre at the minima, wherever the pair is.

        >>> g = Grid(origin=(46.0, 8.0))
        >>> [round(float(v), 3) for v in g.local(0.0, 0.0, 30.0, 40.0)]
        [30.0, 40.0]
        """
        shear, scale = self.jacobian(x, y)
        dy = np.asarray(dy, float)
        return np.asarray(dx, float) - shear * dy, scale * dy

    def jacobian(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`local`'s map at plane point ``(x, y)`` as two numbers: ``shear`` and ``scale``, so that
        east = dx - shear dy and north = scale dy. Smooth over the plane: the mean of two points' maps is the
        map at their midpoint to within (separation / Earth radius)^2."""
        lat0, lon0 = self.origin
        ky0 = metres_per_degree(lat0)[0]
        lat, lon = self.latlon(x, y)
        ky, _ = metres_per_degree(lat)
        p = np.radians(lat)
        dkx = np.radians(-111412.84 * np.sin(p) + 280.5 * np.sin(3 * p) - 0.59 * np.sin(5 * p))  # per degree
        dlon = (lon - lon0 + 180.0) % 360.0 - 180.0
        return dlon * dkx / ky0, ky / ky0

    def stretch(self, x, y) -> np.ndarray:
        """How much longer a short segment at plane point ``(x, y)`` can be on the plane than in its local
        frame: the largest singular value of the inverse of :meth:`local`'s map (1 at the origin). A search
        for pairs within a true distance on the plane widens its radius by it.

        >>> round(float(Grid(origin=(46.0, 8.0)).stretch(0.0, 0.0)), 6)
        1.0
        """
        c, q = self.jacobian(x, y)                      # the map [[1, -c], [0, q]]
        f2 = 1.0 + (c * c + 1.0) / (q * q)                 # the inverse [[1, c/q], [0, 1/q]]: Frobenius^2, det 1/q
        return np.sqrt(0.5 * (f2 + np.sqrt(np.maximum(f2 * f2 - 4.0 / (q * q), 0.0))))

    def path_stretch(self, pos: np.ndarray) -> float:
        """The largest :meth:`stretch` along predicted paths ``pos`` (N, S, >= 2) on the plane, taken at their
        ends (where a path is furthest east or west of the origin, bar a bend)."""
        ends = pos[:, [0, -1]]
        return float(self.stretch(ends[..., 0], ends[..., 1]).max())

    def cells(self, lat, lon) -> list[str]:
        """Cell ids ``"<column>,<row>"`` (integers, east and north of the origin's cell)."""
        return self.cells_xy(*self.xy(lat, lon))

    def cells_xy(self, x, y) -> list[str]:
        """Cell ids of plane coordinates (metres east and north of the origin)."""
        i = np.floor(np.atleast_1d(x) / self.g_m + 0.5).astype(int)
        j = np.floor(np.atleast_1d(y) / self.g_m + 0.5).astype(int)
        return [f"{a},{b}" for a, b in zip(i.tolist(), j.tolist())]

    def station(self, cell: str) -> tuple[float, float]:
        """Latitude and longitude of the ground station at the centre of ``cell``."""
        i, j = (int(v) for v in cell.split(","))
        lat, lon = self.latlon(i * self.g_m, j * self.g_m)
        return float(lat), float(lon)


@dataclass(frozen=True)
class TrackConfig:
    """How tracks are kept; ``grid_m`` and ``expire_s`` are ``follow``'s and ``nodes``' settings too
    (:mod:`rlstm_utils.core.settings`: their option, default and range live here)."""

    capacity: int = setting(32, rule=Rule("int", "an integer >= 2", lo=2))    # points kept per track
    expire_s: float = setting(60.0, rule=Rule("float", "a number of seconds > 0 and <= 86,400", lo=0, lo_open=True,
                                              hi=86_400), option="--expire",
                              help="drop a track silent this many feed seconds (default %(default)g)")
    max_tracks: int = setting(50_000, rule=Rule("int", "an integer >= 1", lo=1))   # tracks held at once, at most
    grid_m: float = setting(2000.0, rule=Rule("float", "a number of metres from 10 to 1,000,000", lo=10, hi=1e6),
                            option="--grid-m", help="sub-airspace size g, metres (default %(default)g)")
    spike_reset: int = setting(3, rule=Rule("int", "an integer >= 1", lo=1))   # spikes in a row: the track restarts
    confirm_points: int = setting(3, rule=Rule("int", "an integer >= 1", lo=1))  # kept reports confirming a track
    cleaning: CleaningConfig = field(default_factory=CleaningConfig)

    def __post_init__(self):
        check(self)


class Tracks:
    """All tracks in one pool of slots: ``buf[slot, k] = (t, lat, lon, alt)``, a ring per slot."""

    def __init__(self, config: TrackConfig | None = None, origin: tuple[float, float] | None = None,
                 skipped: Counter | None = None):
        self.config = config or TrackConfig()
        self.grid = Grid(self.config.grid_m, origin)
        self.skipped = Counter() if skipped is None else skipped   # reports refused, by rule
        self.events: Counter = Counter()                           # new, gap, expired, evicted
        self.slot_of: dict[str, int] = {}
        self._grow(min(256, self.config.max_tracks))

    def _grow(self, size: int) -> None:
        old = getattr(self, "buf", np.zeros((0, self.config.capacity, 4)))
        n = len(old)
        self.buf = np.concatenate([old, np.zeros((size - n, self.config.capacity, 4))])
        for name, fill, dtype in (("head", 0, int), ("count", 0, int), ("t_last", -np.inf, float),
                                  ("t_seen", -np.inf, float), ("spikes", 0, int), ("version", 0, int),
                                  ("own_speed", 0.0, float), ("reported_speed", 0.0, float),
                                  ("held_since", -np.inf, float), ("frozen", False, bool)):
            arr = getattr(self, name, np.zeros(0, dtype))
            setattr(self, name, np.concatenate([arr, np.full(size - n, fill, dtype)]))
        self.hex_of: list[str | None] = getattr(self, "hex_of", []) + [None] * (size - n)
        self.callsign: list[str] = getattr(self, "callsign", []) + [""] * (size - n)
        self.free = getattr(self, "free", []) + list(range(size - 1, n - 1, -1))

    def __len__(self) -> int:
        return len(self.slot_of)

    def _slot(self, ident: str) -> int:
        slot = self.slot_of.get(ident)
        if slot is not None:
            return slot
        if not self.free:
            if len(self.buf) < self.config.max_tracks:
                self._grow(min(2 * len(self.buf), self.config.max_tracks))
            else:   # full: the longest-silent track makes room
                self._release(int(np.argmin(np.where(self.count > 0, self.t_seen, np.inf))), "evicted")
        slot = self.free.pop()
        self.slot_of[ident] = slot
        self.hex_of[slot] = ident
        self.events["new"] += 1
        return slot

    def _release(self, slot: int, why: str) -> None:
        del self.slot_of[self.hex_of[slot]]
        self.hex_of[slot], self.callsign[slot] = None, ""
        self.count[slot] = self.head[slot] = self.spikes[slot] = 0
        self.t_last[slot] = self.t_seen[slot] = -np.inf
        self.own_speed[slot] = self.reported_speed[slot] = 0.0
        self.held_since[slot], self.frozen[slot] = -np.inf, False
        self.version[slot] += 1
        self.free.append(slot)
        self.events[why] += 1

    def _refuse(self, rule: str) -> None:
        self.skipped[rule] += 1

    def add(self, p: Position) -> int | None:
        """Clean ``p`` against its track and append it; the slot, or None if refused (counted)."""
        values = (p.t, p.lat, p.lon, p.alt)
        if not all(map(math.isfinite, values)):    # as cleaning.py: NaN is missing, an infinity non_finite
            return self._refuse("missing" if any(map(math.isnan, values)) else "non_finite")
        if abs(p.lat) > 90 or abs(p.lon) > 180 or p.alt < -500:
            return self._refuse("out_of_range")
        if self.grid.origin is not None and self._far(p):
            self.events["far_from_origin"] += 1        # kept; its cell is sheared there: said once
            if self.events["far_from_origin"] == 1:
                log.warning("a report %.0f km from the local plane's origin %s (%s): pair separations stay exact "
                            "(each pair is measured in its own frame), but the sub-airspace cells are sheared "
                            "there and the search for pairs widens; give --origin near the traffic",
                            self._far(p), self.grid.origin, p.hex)
        slot = self._slot(p.hex)
        if p.t == self.t_seen[slot]:
            return self._refuse("duplicate_time")
        if p.t < self.t_seen[slot]:
            return self._refuse("backwards_time")
        self.t_seen[slot] = p.t
        cfg = self.config.cleaning
        repeat = False
        if self.count[slot]:
            t0, lat0, lon0, alt0 = self.buf[slot, (self.head[slot] - 1) % self.config.capacity]
            dt = p.t - t0
            repeat = lat0 == p.lat and lon0 == p.lon and alt0 == p.alt
            if repeat and dt <= TIME_JITTER_S:              # one frame received twice
                return self._refuse("duplicate_time")
            if repeat and frozen(p.t - self.held_since[slot], self.reported_speed[slot], cfg, self.own_speed[slot]):
                return self._freeze(slot, p)
            ky, kx = metres_per_degree(0.5 * (lat0 + p.lat))
            dlon = (p.lon - lon0 + 180.0) % 360.0 - 180.0
            dist = float(np.hypot((p.lat - lat0) * ky, dlon * kx))
            if dt > cfg.max_gap_s:
                self.count[slot] = 0
                self.events["gap"] += 1
                if self.spikes[slot]:   # heard all along but refused as spikes: restart at the speed they showed
                    self.own_speed[slot] = dist / dt
                    self.events["gap_after_spikes"] += 1
            elif repeat:
                pass                    # a hover: the UAV is still there; its own speed (its last move) is kept
            else:
                limit = speed_limit(cfg, max(self.own_speed[slot], self.reported_speed[slot]))
                if not within_reach(dist, p.alt - alt0, dt, limit, cfg.max_vrate_ms, quantised=True):
                    self.spikes[slot] += 1
                    if self.spikes[slot] < self.config.spike_reset:
                        return self._refuse("spike")
                    self.count[slot] = 0             # restart here, at the speed the refused reports showed
                    self.own_speed[slot] = dist / dt
                    self.events["spike_reset"] += 1
                else:
                    self.own_speed[slot] = dist / dt
        self.spikes[slot], self.frozen[slot] = 0, False          # kept: a move, or a repeat trusted as a hover
        if not repeat:
            self.held_since[slot] = p.t                          # a new position, held from now
        self.buf[slot, self.head[slot]] = (p.t, p.lat, p.lon, p.alt)
        self.head[slot] = (self.head[slot] + 1) % self.config.capacity
        self.count[slot] += 1
        self.t_last[slot] = p.t
        if self.grid.origin is None and self.count[slot] == self.config.confirm_points:
            first = self.buf[slot, (self.head[slot] - self.config.confirm_points) % self.config.capacity]
            self.grid.origin = (float(first[1]), float(first[2]))
            log.info("origin of the local plane: %.6f, %.6f (the first report of %s, the first confirmed "
                     "track)", *self.grid.origin, p.hex)
        return slot

    def _freeze(self, slot: int, p: Position) -> None:
        """Refuse a repeat :func:`.cleaning.frozen` calls frozen; the track is marked until its position moves."""
        if not self.frozen[slot]:
            self.frozen[slot] = True
            self.events["frozen"] += 1
            log.warning("%s: position frozen (held %.0f s, reported speed %.1f m/s): its repeats are not trusted "
                        "until it moves", p.hex, p.t - self.held_since[slot], self.reported_speed[slot])
        return self._refuse("frozen_position")

    def _far(self, p: Position) -> float:
        """The report's distance from the origin in km when it is beyond ``FAR_KM`` (else 0)."""
        lat0, lon0 = self.grid.origin
        dlon = (p.lon - lon0 + 180.0) % 360.0 - 180.0
        km = 111.2 * math.hypot(p.lat - lat0, dlon * math.cos(math.radians(0.5 * (p.lat + lat0))))
        return km if km > FAR_KM else 0.0

    def set_velocity(self, ident: str, ground_speed_ms: float) -> None:
        """A track's reported ground speed (``MSG,4``): it raises the track's speed limit."""
        slot = self.slot_of.get(ident)
        if slot is not None and np.isfinite(ground_speed_ms):
            self.reported_speed[slot] = ground_speed_ms

    def set_callsign(self, ident: str, call: str) -> None:
        slot = self.slot_of.get(ident)
        if slot is not None:
            self.callsign[slot] = call

    def expire(self, now: float, ahead: float = np.inf) -> list[str]:
        """Drop tracks silent since ``now - expire_s`` (feed time), and any whose last report is later
        than ``ahead`` (left ahead of a feed clock that jumped back); their hex idents."""
        gone = []
        for mask, why in ((self.t_seen < now - self.config.expire_s, "expired"), (self.t_seen > ahead, "ahead")):
            idents = [self.hex_of[s] for s in np.flatnonzero(mask) if self.hex_of[s] is not None]
            for ident in idents:
                self._release(self.slot_of[ident], why)
            gone += idents
        return gone

    def points(self, slots) -> np.ndarray:
        """Points kept for each slot, min(count, capacity)."""
        return np.minimum(self.count[np.asarray(slots, int)], self.config.capacity)

    def windows(self, slots, w: int, pad: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """The last ``w`` points of each slot: X (n, w, 3) lat/lon/alt, T (n, w). Each slot must have >= w, or
        with ``pad`` a slot with fewer starts with copies of its first kept point (at its time)."""
        slots = np.asarray(slots, int)
        back = w - np.arange(w)                                  # w, ..., 1 points back from the head
        if pad:
            back = np.minimum(back[None, :], self.points(slots)[:, None])
        idx = (self.head[slots, None] - back) % self.config.capacity
        pts = self.buf[slots[:, None], idx]
        return pts[..., 1:], pts[..., 0]

    def last(self, slots) -> np.ndarray:
        """Latest kept point per slot, (n, 4): t, lat, lon, alt."""
        slots = np.asarray(slots, int)
        return self.buf[slots, (self.head[slots] - 1) % self.config.capacity]

    def active(self) -> np.ndarray:
        """Slots holding a track with at least one kept point."""
        return np.flatnonzero(self.count > 0)

    def sub_airspace(self, slots) -> list[str]:
        """Grid cell of each slot's latest point."""
        p = self.last(slots)
        return self.grid.cells(p[:, 1], p[:, 2]) if len(p) else []


__all__ = ["Grid", "TrackConfig", "Tracks", "metres_per_degree"]
