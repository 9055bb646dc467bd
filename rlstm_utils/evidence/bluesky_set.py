"""Encounters flown by BlueSky: the test set that no detector was trained or tuned on.

Each encounter is two aircraft flying missions that this module writes as BlueSky commands
(:mod:`.bluesky_sim`) -- a route with speed changes, an orbit, survey lanes, a climb or descent
through other levels, a hover and reposition, a zig-zag inspection, all with OpenAP's rotorcraft
models (DJI Matrice 100/200/600, Phantom 4, Mavic, Amazon's and Matternet's drones, Horsefly), and
a manned EC135 helicopter on low-level legs. BlueSky's autopilot and performance limits fly them in
a light wind (0-3 m/s per site: BlueSky's hover has no position hold, so a hovering drone drifts
with it). An encounter is placed *inside* the missions in two passes: BlueSky flies both missions
once at the site, then the second is moved (east, north, up) and delayed so that at a drawn moment
it is at the drawn miss from the first, and BlueSky flies the pair again. The truth
(:func:`rlstm_utils.encounters.scenario.truth`, from the second pass's 0.2 s states) says what
happened: a drawn conflict may miss, a near miss may lose separation.

============== ======= ==========================================================================
``conflict``   0.40    miss 0-45 m horizontally and 0-12 m vertically
``near``       0.30    55-150 m at 0-12 m, or 0-45 m at 18-45 m vertically
``clear``      0.15    150-400 m apart at that moment
``neighbours`` 0.15    a formation: one mission flown twice, side by side 300-1000 m apart, or
                       stacked 80-150 m above each other
============== ======= ==========================================================================

The project's ADS-B model (:func:`rlstm_utils.data.simulate._broadcast`) turns the states into
reports: per flight a mean interval of 1-5 s (+-20 %), 0-15 % lost, GNSS noise 1.5-4 m per axis
(correlated over 10 s), barometric noise 0.5-2 m; each report also carries the velocity a receiver
decodes from ``MSG,4`` (ground speed, track, vertical rate, with 0.3 m/s and 1 deg of noise).
The mission shapes, their parameter ranges and the motion are this module's and BlueSky's, not the
project's generator's (:mod:`rlstm_utils.encounters.generator`); only the kinds of encounter, the
minima and the ADS-B model are shared, so that the two sets ask the same question.

Encounters fly in waves of up to 25 at sites 20 km apart; :data:`SEEDS` are the frozen test seeds.
"""
from __future__ import annotations

import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from ..data import geo
from ..data.simulate import CENTRE, SimConfig, _broadcast
from ..encounters import scenario
from ..feeds.sbs import hex_idents
from . import bluesky_sim
from .bluesky_sim import DT, Flight

SEEDS = {"test": (4001,)}          # frozen: scored once per detector change (docs/evidence.md)
KINDS = {"conflict": 0.40, "near": 0.30, "clear": 0.15, "neighbours": 0.15}
# OpenAP rotorcraft in BlueSky, with their top speed (m/s, from its rotor/aircraft.json)
DRONES = {"M600": 18.0, "Amzn": 44.0, "Mnet": 11.0, "Phan4": 20.0, "M100": 22.0, "M200": 23.0, "Mavic": 18.0,
          "Horsefly": 22.3}
HELICOPTER, HELICOPTER_SPEED = "EC35", 72.0     # its top speed, m/s
MISSIONS = ("route", "orbit", "survey", "climb", "hover", "zigzag")


@dataclass(frozen=True)
class BlueSkySetConfig:
    duration_s: float = 280.0              # each flight
    moment_s: tuple = (100.0, 200.0)       # the encounter moment within each flight
    helicopter: float = 0.12               # probability the second aircraft is the manned helicopter
    altitude_m: tuple = (50.0, 140.0)
    wind_ms: tuple = (0.0, 3.0)
    conflict_m: tuple = ((0.0, 45.0), (0.0, 12.0))
    near_m: tuple = (((55.0, 150.0), (0.0, 12.0)), ((0.0, 45.0), (18.0, 45.0)))
    clear_m: tuple = (150.0, 400.0)
    beside_m: tuple = (300.0, 1000.0)
    stacked_m: tuple = (80.0, 150.0)
    interval_s: tuple = (1.0, 5.0)
    p_lost: tuple = (0.0, 0.15)
    gnss_sigma_m: tuple = (1.5, 4.0)
    baro_sigma_m: tuple = (0.5, 2.0)
    velocity_sigma: tuple = (0.3, 1.0)     # MSG,4 noise: m/s (speed, climb rate), deg (track)
    per_wave: int = 25
    spacing_m: float = 20_000.0
    lead_s: float = 40.0                   # from a wave's start to its first flight
    wave_gap_s: float = 60.0
    min_h_m: float = 50.0
    min_v_m: float = 15.0


def _unit(angle: float) -> np.ndarray:
    return np.array([np.sin(angle), np.cos(angle)])          # a true heading (from north, clockwise)


def _legs(heading: float, lengths, turns, speeds) -> tuple:
    """Waypoints (east, north, speed) of legs flown from the origin."""
    p, out = np.zeros(2), []
    for length, turn, v in zip(lengths, turns, speeds):
        heading += turn
        p = p + length * _unit(heading)
        out.append((float(p[0]), float(p[1]), float(v)))
    return tuple(out)


def mission(rng, kind: str, actype: str, z: float, duration_s: float) -> Flight:
    """A mission from the origin at altitude ``z`` (ident ``"?"``, created at 0)."""
    vmax = HELICOPTER_SPEED if actype == HELICOPTER else DRONES[actype]
    speed = float(rng.uniform(30, 60) if actype == HELICOPTER else rng.uniform(0.35, 0.85) * min(vmax, 25.0))
    h = float(rng.uniform(0, 2 * np.pi))
    reach = speed * duration_s
    orders: list = []
    if actype == HELICOPTER:                            # low-level legs that keep turning back near the site
        n = 12
        wps = _legs(h, rng.uniform(500, 1500, n), rng.choice([-1, 1], n) * rng.uniform(np.radians(90),
                    np.radians(170), n), np.clip(speed * rng.uniform(0.8, 1.2, n), 20, vmax))
    elif kind == "orbit":
        r = float(rng.uniform(60, 300))
        side = rng.choice([-1, 1])
        centre = r * _unit(h + side * np.pi / 2)
        start = np.arctan2(-centre[0], -centre[1])
        laps = int(np.ceil(reach / (2 * np.pi * r))) + 1
        angles = start + side * np.linspace(0, 2 * np.pi * laps, 12 * laps + 1)[1:]
        wps = tuple((float(centre[0] + r * np.sin(a)), float(centre[1] + r * np.cos(a)), speed) for a in angles)
    elif kind == "survey":
        lane, gap = float(rng.uniform(200, 600)), float(rng.uniform(40, 120))
        side = rng.choice([-1, 1])
        n = int(np.ceil(reach / (lane + gap))) + 1
        along, across = _unit(h), _unit(h + side * np.pi / 2)
        pts = []
        for k in range(n):
            end = lane if k % 2 == 0 else 0.0
            pts += [along * end + across * gap * k, along * end + across * gap * (k + 1)]
        wps = tuple((float(x), float(y), speed) for x, y in pts)
    elif kind == "zigzag":
        speed = float(rng.uniform(3, 8))
        n = int(np.ceil(speed * duration_s / 60)) + 2
        turn = float(rng.uniform(np.radians(60), np.radians(100)))
        wps = _legs(h, rng.uniform(60, 150, n), [0.0] + [turn * (-1) ** k for k in range(1, n)], [speed] * n)
    else:                                               # route, climb, hover: legs with turns and speed changes
        n = int(np.ceil(reach / 250)) + 2
        wps = _legs(h, rng.uniform(200, 700, n), rng.choice([-1, 1], n) * rng.uniform(np.radians(20),
                    np.radians(120), n), np.clip(speed * rng.uniform(0.7, 1.3, n), 2.0, vmax))
        if kind == "climb":                             # through other levels, once or there and back
            at = float(rng.uniform(40, 160))
            dz = float(rng.choice([-1, 1]) * rng.uniform(30, 70))
            rate = float(rng.uniform(1.0, 4.0))
            orders.append((at, "ALT", (max(z + dz, 15.0), rate)))
            if rng.random() < 0.5:
                orders.append((at + abs(dz) / rate + float(rng.uniform(10, 60)), "ALT", (z, rate)))
        if kind == "hover":
            at = float(rng.uniform(30, 150))
            orders += [(at, "SPD", 0.0), (at + float(rng.uniform(20, 80)), "SPD", speed)]
    return Flight("?", actype, 0.0, (0.0, 0.0, z), float(np.degrees(h)) % 360, speed, wps, tuple(orders), duration_s)


def _miss(rng, kind: str, c: BlueSkySetConfig) -> tuple[float, float]:
    if kind == "conflict":
        h, v = c.conflict_m
    elif kind == "near":
        h, v = c.near_m[int(rng.integers(2))]
    else:
        h, v = c.clear_m, c.conflict_m[1]
    return float(rng.uniform(*h)), float(rng.uniform(*v) * rng.choice([-1, 1]))


def _design(rng, c: BlueSkySetConfig) -> dict:
    kind = str(rng.choice(list(KINDS), p=list(KINDS.values())))
    d = {"kind": kind}
    for side in "ab":
        heli = side == "b" and kind != "neighbours" and rng.random() < c.helicopter
        d[f"type_{side}"] = HELICOPTER if heli else str(rng.choice(list(DRONES)))
        d[f"pattern_{side}"] = "helicopter" if heli else str(rng.choice(MISSIONS))
        d[f"moment_{side}"] = round(float(rng.uniform(*c.moment_s)) / DT) * DT
    d["z_a"] = float(rng.uniform(*c.altitude_m))
    d["z_b"] = float(rng.uniform(*c.altitude_m))
    if kind == "neighbours":
        d.update(type_b=d["type_a"], pattern_b=d["pattern_a"], moment_b=d["moment_a"])
        stacked = rng.random() < 0.5
        d["miss_h_m"] = float(rng.uniform(0, 30) if stacked else rng.uniform(*c.beside_m))
        d["miss_v_m"] = float(rng.uniform(*c.stacked_m) if stacked else rng.uniform(-5, 5))
    else:
        d["miss_h_m"], d["miss_v_m"] = _miss(rng, kind, c)
    d["miss_bearing"] = float(rng.uniform(0, 2 * np.pi))
    d["vehicle_a"] = "multirotor"
    d["vehicle_b"] = "helicopter" if d["type_b"] == HELICOPTER else "multirotor"
    return d


def _sites(c: BlueSkySetConfig) -> np.ndarray:
    side = int(np.ceil(np.sqrt(c.per_wave)))
    k = np.arange(c.per_wave)
    return np.stack([(k % side - (side - 1) / 2), (k // side - (side - 1) / 2)], 1) * c.spacing_m


def _tracks(states: pd.DataFrame) -> dict:
    """ident -> its states (sorted by time)."""
    return {k: g.sort_values("t") for k, g in states.groupby("ident", sort=False)}


def _at(track: pd.DataFrame, t: float) -> np.ndarray:
    k = int(np.argmin(np.abs(track.t.to_numpy() - t)))
    return track[["x", "y", "z"]].to_numpy()[k]


def _fly(flights, winds, until_s: float, workdir) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        path = bluesky_sim.write(flights, Path(tmp) / "set.scn", winds=winds)
        return _tracks(bluesky_sim.fly(path, until_s, workdir=workdir))


def _reports(rng, name: str, track: pd.DataFrame, d: dict, side: str, c: BlueSkySetConfig) -> pd.DataFrame:
    mean = rng.uniform(*c.interval_s)
    cfg = replace(SimConfig(), interval_s=(0.8 * mean, 1.2 * mean), p_lost=rng.uniform(*c.p_lost),
                  gnss_sigma_m=rng.uniform(*c.gnss_sigma_m), baro_sigma_m=rng.uniform(*c.baro_sigma_m))
    ts = track.t.to_numpy() - track.t.iloc[0]
    xyz = track[["x", "y", "z"]].to_numpy()
    times, true, meas = _broadcast(rng, ts, xyz, 10 ** 9, cfg)
    k = np.clip(np.searchsorted(ts, times), 0, len(ts) - 1)
    sv, st = c.velocity_sigma
    lat0, lon0, alt0 = CENTRE
    lat, lon, _ = geo.enu_to_geodetic(meas[:, 0], meas[:, 1], 0.0, lat0, lon0, alt0)
    lat_t, lon_t, _ = geo.enu_to_geodetic(true[:, 0], true[:, 1], 0.0, lat0, lon0, alt0)
    n = len(times)
    return pd.DataFrame({
        "traj_id": name, "flight_id": name, "t": track.t.iloc[0] + times, "lat": lat, "lon": lon,
        "alt": alt0 + meas[:, 2], "source": "bluesky", "vehicle": d[f"vehicle_{side}"], "mission": d[f"pattern_{side}"],
        "actype": d[f"type_{side}"], "lat_true": lat_t, "lon_true": lon_t, "alt_true": alt0 + true[:, 2],
        "interval_s": round(mean, 2),
        "speed_ms": np.abs(track.gs.to_numpy()[k] + sv * rng.standard_normal(n)),
        "track_deg": (track.trk.to_numpy()[k] + st * rng.standard_normal(n)) % 360,
        "vrate_ms": track.vs.to_numpy()[k] + sv * rng.standard_normal(n)})


def check_apart(tracks: dict, encounter_of: dict, min_m: float = 2000.0) -> None:
    """No two flights of different encounters ever come within ``min_m`` (every 2 s)."""
    every = pd.concat([g.assign(e=encounter_of[k]) for k, g in tracks.items()])
    every = every[np.isclose(every.t % 2.0, 0) | np.isclose(every.t % 2.0, 2.0)]
    for t, g in every.groupby("t"):
        if len(g) < 2:
            continue
        xy, e = g[["x", "y"]].to_numpy(), g.e.to_numpy()
        d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
        d[e[:, None] == e[None, :]] = np.inf
        if d.min() < min_m:
            i, j = np.unravel_index(np.argmin(d), d.shape)
            raise RuntimeError(f"encounters {e[i]} and {e[j]} come within {d.min():.0f} m at t={t:g} s: "
                               "the sites are too close")


def draw(n: int, seed: int, config: BlueSkySetConfig | None = None, paths: dict | None = None,
         workdir: Path | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``n`` encounters from ``seed``, flown by BlueSky: (the reports in the tidy schema with ``*_true``,
    velocity and ``encounter`` columns, ``t`` in seconds on one feed clock; one truth row per encounter: its
    drawn parameters and :func:`rlstm_utils.encounters.scenario.truth`'s columns). ``paths`` receives each
    flight's true path, ``name -> (times, ENU xyz)`` on the 0.2 s grid."""
    c = config or BlueSkySetConfig()
    rng = np.random.default_rng(seed)
    designs = [_design(rng, c) for _ in range(n)]
    sites = _sites(c)
    before = c.moment_s[1]
    wave_s = c.lead_s + before + (c.duration_s - c.moment_s[0]) + c.wave_gap_s
    names = {e: (f"B{seed}-{e:04d}A", f"B{seed}-{e:04d}B") for e in range(n)}     # BlueSky's upper case
    idents = hex_idents([x for pair in names.values() for x in pair])
    alone, winds = [], []
    for e, d in enumerate(designs):
        w, k = divmod(e, c.per_wave)
        site = sites[k]
        meet = w * wave_s + c.lead_s + before              # the wave's encounter moment
        if w == 0:
            wind = rng.uniform(*c.wind_ms)
            winds.append((float(site[0]), float(site[1]), float(rng.uniform(0, 360)), float(wind)))
        d["meet"] = meet
        d["flights"] = {}
        for s in "ab":
            if s == "b" and d["kind"] == "neighbours":
                continue
            f = mission(rng, d[f"pattern_{s}"] if d[f"type_{s}"] != HELICOPTER else "route", d[f"type_{s}"],
                        d[f"z_{s}"], c.duration_s)
            f = f.moved(site[0], site[1], 0.0, meet - d[f"moment_{s}"], ident=names[e]["ab".index(s)])
            d["flights"][s] = f
            alone.append(f)
    until = (n - 1) // c.per_wave * wave_s + wave_s
    first = _fly(alone, winds, until, workdir)
    paired = []
    for e, d in enumerate(designs):
        fa = d["flights"]["a"]
        miss = d["miss_h_m"] * np.array([np.cos(d["miss_bearing"]), np.sin(d["miss_bearing"])])
        pa = _at(first[fa.ident], d["meet"])
        if d["kind"] == "neighbours":
            fb = fa.moved(miss[0], miss[1], d["miss_v_m"], ident=names[e][1])
        else:
            fb0 = d["flights"]["b"]
            pb = _at(first[fb0.ident], d["meet"])
            target = np.array([*(pa[:2] + miss), pa[2] + d["miss_v_m"]])
            dx = target - pb
            lift = max(0.0, 10.0 - (first[fb0.ident].z.min() + dx[2]))   # the second never below 10 m: lift both
            fa, dx[2] = fa.moved(dz=lift), dx[2] + lift
            fb = fb0.moved(*dx)
        paired += [fa, fb]
    second = _fly(paired, winds, until, workdir)
    check_apart(second, {f: e for e in range(n) for f in names[e]})
    frames, rows = [], []
    for e, d in enumerate(designs):
        truths = {}
        for s, name in zip("ab", names[e]):
            tr = second[name]
            frames.append(_reports(rng, name, tr, d, s, c).assign(encounter=e))
            truths[name] = (tr.t.to_numpy(), tr[["x", "y", "z"]].to_numpy())
            if paths is not None:
                paths[name] = truths[name]
        pair = names[e]
        tr = scenario.truth(truths, {pair: d["kind"]}, c.min_h_m, c.min_v_m)
        row = tr[(tr.a == pair[0]) & (tr.b == pair[1])].iloc[0].to_dict()
        row.update(a_hex=idents[pair[0]], b_hex=idents[pair[1]])
        keep = {k: v for k, v in d.items() if k not in ("flights", "meet", "z_a", "z_b")}
        rows.append({"encounter": e, **keep, **row})
    truth = pd.DataFrame(rows).drop(columns=["planned"]).rename(columns={"kind": "planned"})
    return pd.concat(frames, ignore_index=True), truth


__all__ = ["DRONES", "HELICOPTER", "KINDS", "MISSIONS", "SEEDS", "BlueSkySetConfig", "check_apart", "draw", "mission"]
