"""BlueSky flies what the project writes: a scenario file in, every aircraft's state each 0.2 s out.

`BlueSky <https://github.com/TUDelft-CNS-ATM/bluesky>`_ (``bluesky-simulator``) is an open air-traffic
simulator with its own performance models (OpenAP's rotorcraft: DJI Matrice 600, Amazon's and
Matternet's delivery drones, the EC135 helicopter, ...), autopilot (route following with turn
anticipation, speed and altitude changes within each type's limits) and wind field. Nothing of it is
shared with the project's own simulators, which is why it is the independent source of encounters
(:mod:`.bluesky_set`).

A :class:`Flight` is written as BlueSky stack commands (``CRE``, ``ADDWPT``, ``SPD``, ``ALT``, ``DEL``)
in a ``.scn`` file with ``HH:MM:SS.hh>`` times; :func:`fly` runs BlueSky headless on it
(``bluesky.init(mode="sim", detached=True)``, no network, no window) and samples its traffic
arrays after every step. Positions are given in local east-north-up metres about ``centre`` and
converted with :mod:`rlstm_utils.data.geo`; BlueSky's units (feet, knots, feet per minute) stay inside
this module.
"""
from __future__ import annotations

import contextlib
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..core import paths
from ..data import geo
from ..data.simulate import CENTRE

FT = 0.3048          # m
KT = 1852 / 3600     # m/s
FPM = FT / 60        # m/s
DT = 0.2             # BlueSky's step, s: the truth grid of the project's encounter truth


@dataclass(frozen=True)
class Flight:
    """One aircraft as BlueSky is told to fly it, in metres and seconds.

    ``start``: (east, north, up) at creation, ``t0`` s after the scenario start, flying ``heading_deg``
    (true) at ``speed_ms``; ``waypoints``: (east, north, speed m/s) flown in order (BlueSky's LNAV), the
    altitude held unless an order changes it; ``orders``: (s after creation, ``"SPD"`` m/s | ``"ALT"``
    (up m, climb rate m/s)); deleted ``duration_s`` after creation."""

    ident: str
    actype: str
    t0: float
    start: tuple
    heading_deg: float
    speed_ms: float
    waypoints: tuple = ()
    orders: tuple = ()
    duration_s: float = 260.0

    def moved(self, dx: float = 0.0, dy: float = 0.0, dz: float = 0.0, dt: float = 0.0, ident: str | None = None):
        """The same flight ``dt`` s later and moved by (dx, dy, dz) m: every position and altitude order too."""
        orders = tuple((s, kind, (v[0] + dz, v[1]) if kind == "ALT" else v) for s, kind, v in self.orders)
        return Flight(ident or self.ident, self.actype, self.t0 + dt,
                      (self.start[0] + dx, self.start[1] + dy, self.start[2] + dz), self.heading_deg,
                      self.speed_ms, tuple((x + dx, y + dy, v) for x, y, v in self.waypoints), orders,
                      self.duration_s)


def _clock(t: float) -> str:
    cs = round(t * 100)
    h, rest = divmod(cs, 360_000)
    m, rest = divmod(rest, 6_000)
    return f"{h:02d}:{m:02d}:{rest // 100:02d}.{rest % 100:02d}"


def _latlon(x: float, y: float, centre) -> tuple[float, float]:
    lat, lon, _ = geo.enu_to_geodetic(np.array([x]), np.array([y]), 0.0, *centre)
    return float(lat[0]), float(lon[0])


def commands(flight: Flight, centre=CENTRE) -> list[tuple[float, str]]:
    """(scenario time s, BlueSky command) of one flight."""
    f, out = flight, []
    lat, lon = _latlon(f.start[0], f.start[1], centre)
    out.append((f.t0, f"CRE {f.ident} {f.actype} {lat:.7f} {lon:.7f} {f.heading_deg % 360:.2f} "
                      f"{f.start[2] / FT:.1f} {f.speed_ms / KT:.2f}"))
    for x, y, v in f.waypoints:
        lat, lon = _latlon(x, y, centre)
        out.append((f.t0, f"ADDWPT {f.ident} {lat:.7f} {lon:.7f} , {v / KT:.2f}"))
    if f.waypoints:
        out.append((f.t0, f"LNAV {f.ident} ON"))
    for s, kind, value in f.orders:
        if kind == "SPD":
            out.append((f.t0 + s, f"SPD {f.ident} {value / KT:.2f}"))
        elif kind == "ALT":
            out.append((f.t0 + s, f"ALT {f.ident} {value[0] / FT:.1f} {value[1] / FPM:.0f}"))
        else:
            raise ValueError(f"flight {f.ident}: unknown order {kind!r} (SPD or ALT)")
    out.append((f.t0 + f.duration_s, f"DEL {f.ident}"))
    return out


def scenario(flights, centre=CENTRE, winds=()) -> str:
    """The ``.scn`` text: a 0.2 s step, BlueSky's own conflict detection off (the peer detector of
    :mod:`.peer` runs on the reports instead), ``winds`` as (east, north, from deg, m/s) points of its wind
    field, then every flight's commands in time order."""
    lines = [(0.0, f"DT {DT}"), (0.0, "CDMETHOD OFF")]
    for x, y, direction, speed in winds:
        lat, lon = _latlon(x, y, centre)
        lines.append((0.0, f"WIND {lat:.6f} {lon:.6f} {direction % 360:.1f} {speed / KT:.2f}"))
    lines += sorted((c for f in flights for c in commands(f, centre)), key=lambda c: c[0])
    return "".join(f"{_clock(t)}>{cmd}\n" for t, cmd in lines)


def write(flights, path, centre=CENTRE, winds=()) -> Path:
    path = Path(path)
    text = scenario(flights, centre, winds)
    paths.write_atomic(path, lambda tmp: tmp.write_text(text))
    return path


_STARTED = False


def _start(workdir: Path) -> None:
    """BlueSky once per process, headless; its console chatter is swallowed."""
    global _STARTED
    if _STARTED:
        return
    import bluesky

    workdir.mkdir(parents=True, exist_ok=True)
    with contextlib.redirect_stdout(io.StringIO()):
        bluesky.init(mode="sim", detached=True, workdir=str(workdir))
    _STARTED = True


def fly(scn_path, until_s: float, centre=CENTRE, workdir: Path | None = None) -> pd.DataFrame:
    """Run BlueSky on ``scn_path`` for ``until_s`` seconds: one row per aircraft per 0.2 s step --
    ``t`` (s), ``ident`` (upper case, as BlueSky keeps it), ``x``, ``y`` (east, north m about ``centre``),
    ``z`` (altitude m), ``gs`` (m/s), ``trk`` (deg), ``vs`` (m/s). A command BlueSky refuses, or a flight it
    did not create, raises naming the file."""
    import bluesky as bs

    _start(workdir or paths.cache_dir() / "bluesky")
    echoed = io.StringIO()
    rows, seen, substituted = [], set(), {}
    with contextlib.redirect_stdout(echoed), contextlib.redirect_stderr(echoed):
        bs.stack.stack(f"IC {Path(scn_path).resolve()}")
        bs.sim.step()
        for _ in range(math.ceil(until_s / DT)):
            bs.sim.step()
            n = bs.traf.ntraf
            for i in [i for i, ident in enumerate(bs.traf.id) if ident not in seen]:   # just created
                seen.add(bs.traf.id[i])
                model = str(bs.traf.perf.actype[i])
                if model.upper() != str(bs.traf.type[i]).upper():
                    substituted[bs.traf.id[i]] = (bs.traf.type[i], model)
            if n:
                t = round(bs.sim.simt / DT) * DT
                rows.append((np.full(n, t), np.array(bs.traf.id), bs.traf.lat.copy(), bs.traf.lon.copy(),
                             bs.traf.alt.copy(), bs.traf.gs.copy(), bs.traf.trk.copy(), bs.traf.vs.copy()))
    _refused(echoed.getvalue(), scn_path)
    if substituted:
        ident, (asked, model) = next(iter(substituted.items()))
        raise RuntimeError(f"{scn_path}: BlueSky has no performance model of {asked!r} (flight {ident}) and flew it "
                           f"as {model!r}; use a type of its OpenAP models")
    created = {cmd.split()[1].upper() for line in Path(scn_path).read_text().splitlines()
               for cmd in [line.partition(">")[2]] if cmd.startswith("CRE ")}
    flown = set(np.concatenate([r[1] for r in rows])) if rows else set()
    if created - flown:
        raise RuntimeError(f"{scn_path}: BlueSky did not create {sorted(created - flown)[:5]} (an unknown aircraft "
                           "type, or a creation after the end of the run)")
    if not rows:
        return pd.DataFrame(columns=["t", "ident", "x", "y", "z", "gs", "trk", "vs"])
    t, ident, lat, lon, alt, gs, trk, vs = (np.concatenate(c) for c in zip(*rows))
    x, y, _ = geo.geodetic_to_enu(lat, lon, 0.0, *centre)
    return pd.DataFrame({"t": np.round(t, 1), "ident": ident, "x": x, "y": y, "z": alt, "gs": gs, "trk": trk,
                         "vs": vs})


def _refused(echo: str, scn_path) -> None:
    bad = [line for line in echo.splitlines() if "Error" in line or "error" in line or "Unknown" in line]
    if bad:
        raise RuntimeError(f"{scn_path}: BlueSky refused a command: {bad[0].strip()}")


__all__ = ["DT", "Flight", "commands", "fly", "scenario", "write"]
