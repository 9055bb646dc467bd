"""The flight patterns UAVs fly, as timed reference paths, and an autopilot that flies many of them in lockstep.

Each pattern is a function ``(rng, vehicle, speed, duration) -> (times, xyz)``: timed waypoints in
East-North-Up metres, starting at the origin heading east, dense enough (one per ~2 m along arcs)
that linear interpolation between them is the path itself:

============== ======================================================================================
``transit``    point to point at one level, one gentle heading change (0-20 deg)
``survey``     lanes of 200-600 m, 40-120 m apart, joined by half-circle turns (boustrophedon)
``orbit``      a loiter circle of 60-300 m radius (fixed wing: at least v^2 / 5 m), either direction
``inspection`` a line (power line, pipeline): legs of 100-300 m turning 10-45 deg, the level changing
               by up to 10 m per leg; multirotor at 3-10 m/s
``delivery``   climb from 10 m to a 60-120 m cruise at 2-4 m/s, cruise, descend to the drop point,
               hover 10-30 s, climb again and head back
``hover``      hover 15-45 s, reposition 80-300 m, hover again, ... (multirotor only)
============== ======================================================================================

:func:`fly` then flies the references of N vehicles together on a 0.2 s grid (one NumPy step for
all, as :mod:`.simulate` flies one): the autopilot steers towards its reference with limited
acceleration (3 m/s^2 multirotor, 2 m/s^2 fixed wing) while Ornstein-Uhlenbeck gusts push it off.
"""
from __future__ import annotations

import numpy as np

DT = 0.2                                       # truth step, seconds
SPEEDS = {"multirotor": (5.0, 20.0), "fixed-wing": (15.0, 35.0)}   # m/s, drawn per flight
ACCEL = {"multirotor": 3.0, "fixed-wing": 2.0}                      # m/s^2, the autopilot's limit


def _arc(centre, radius, a0, a1, z0, z1):
    """Points along a circle arc from angle ``a0`` to ``a1`` (radians), the level going from z0 to z1."""
    n = max(int(abs(a1 - a0) * radius / 2.0), 2)
    a = np.linspace(a0, a1, n)
    return np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a), np.linspace(z0, z1, n)], 1)


class _Path:
    """Timed waypoints built leg by leg: ``go`` along points at a speed, ``hold`` in place."""

    def __init__(self, start):
        self.t, self.p = [0.0], [np.asarray(start, float)]

    def go(self, points, speed):
        pts = np.asarray(points, float)
        steps = np.linalg.norm(np.diff(np.vstack([self.p[-1], pts]), axis=0), axis=1)
        self.t.extend(self.t[-1] + np.cumsum(steps) / speed)
        self.p.extend(pts)
        return self

    def to(self, point, speed):
        return self.go([point], speed)

    def hold(self, seconds):
        self.t.append(self.t[-1] + seconds)
        self.p.append(self.p[-1])
        return self

    @property
    def end(self):
        return self.t[-1]

    def done(self, duration):
        t, p = np.asarray(self.t), np.asarray(self.p)
        keep = np.concatenate([[True], np.diff(t) > 1e-9])       # two waypoints at one time: keep the first
        return t[keep], p[keep]


def transit(rng, vehicle, speed, duration):
    z = rng.uniform(40, 120)
    turn = np.radians(rng.uniform(-20, 20))
    half = speed * duration / 2 + 50
    mid = np.array([half, 0.0, z])
    end = mid + 2 * half * np.array([np.cos(turn), np.sin(turn), 0.0])
    return _Path([0, 0, z]).to(mid, speed).to(end, speed).done(duration)


def survey(rng, vehicle, speed, duration):
    z = rng.uniform(40, 120)
    lane = rng.uniform(200, 600)
    gap = max(rng.uniform(40, 120), (speed ** 2 / 2.5) if vehicle == "fixed-wing" else 0.0)
    path, y, east = _Path([0, 0, z]), 0.0, True
    while path.end < duration:                    # a lane, then a half circle out beyond its end
        x1 = lane if east else 0.0
        path.to([x1, y, z], speed)
        path.go(_arc([x1, y + gap / 2], gap / 2, -np.pi / 2, np.pi / 2 if east else -1.5 * np.pi, z, z), speed)
        y, east = y + gap, not east
    return path.done(duration)


def orbit(rng, vehicle, speed, duration):
    z = rng.uniform(40, 120)
    radius = max(rng.uniform(60, 300), speed ** 2 / 5 if vehicle == "fixed-wing" else 0.0)
    turns = speed * duration / (2 * np.pi * radius) + 1
    sign = rng.choice([-1, 1])
    centre = [0.0, sign * radius]                         # the start (origin) is on the circle, heading east
    a0 = -sign * np.pi / 2
    return _Path([0, 0, z]).go(_arc(centre, radius, a0, a0 + sign * 2 * np.pi * turns, z, z), speed).done(duration)


def inspection(rng, vehicle, speed, duration):
    z = rng.uniform(20, 60)
    path, heading, pos = _Path([0, 0, z]), 0.0, np.array([0.0, 0.0, z])
    while path.end < duration:
        leg = rng.uniform(100, 300)
        pos = pos + [leg * np.cos(heading), leg * np.sin(heading), 0.0]
        pos[2] = np.clip(pos[2] + rng.uniform(-10, 10), 15, 80)
        path.to(pos.copy(), speed)
        heading += rng.choice([-1, 1]) * np.radians(rng.uniform(10, 45))
    return path.done(duration)


def delivery(rng, vehicle, speed, duration):
    cruise, rate = rng.uniform(60, 120), rng.uniform(2, 4)
    far = speed * duration * rng.uniform(0.25, 0.4)
    path = _Path([0, 0, 10.0])
    if vehicle == "multirotor":                   # straight up, across, down, drop, up and back
        path.to([0, 0, cruise], rate).to([far, 0, cruise], speed).to([far, 0, 10.0], rate).hold(rng.uniform(10, 30))
        path.to([far, 0, cruise], rate).to([-speed * duration, 0, cruise], speed)
    else:                                         # climbing and descending legs at the glide rate, no hover
        run = speed * (cruise - 10) / rate
        path.to([run, 0, cruise], speed).to([run + far, 0, cruise], speed).to([2 * run + far, 0, 20.0], speed)
        path.to([3 * run + far, 0, cruise], speed).to([3 * run + far + speed * duration, 0, cruise], speed)
    return path.done(duration)


def hover(rng, vehicle, speed, duration):
    z = rng.uniform(20, 100)
    path, pos = _Path([0, 0, z]), np.array([0.0, 0.0, z])
    while path.end < duration:
        path.hold(rng.uniform(15, 45))
        a = rng.uniform(0, 2 * np.pi)
        pos = pos + [*(rng.uniform(80, 300) * np.array([np.cos(a), np.sin(a)])), rng.uniform(-10, 10)]
        pos[2] = np.clip(pos[2], 15, 120)
        path.to(pos.copy(), speed)
    return path.done(duration)


PATTERNS = {f.__name__: f for f in (transit, survey, orbit, inspection, delivery, hover)}
FOR_VEHICLE = {"multirotor": tuple(PATTERNS), "fixed-wing": ("transit", "survey", "orbit", "delivery")}


def speed_for(rng, vehicle: str, pattern: str) -> float:
    lo, hi = (3.0, 10.0) if pattern == "inspection" else SPEEDS[vehicle]
    return float(rng.uniform(lo, hi))


def reference(rng, pattern: str, vehicle: str, speed: float, duration: float) -> np.ndarray:
    """The reference positions (T, 3) of ``pattern`` on the grid ``0, DT, ..., duration``."""
    if vehicle not in FOR_VEHICLE or pattern not in FOR_VEHICLE[vehicle]:
        raise ValueError(f"no pattern {pattern!r} for a {vehicle}: choose from {FOR_VEHICLE.get(vehicle)}")
    times, pts = PATTERNS[pattern](rng, vehicle, speed, duration)
    grid = np.arange(round(duration / DT) + 1) * DT
    return np.stack([np.interp(grid, times, pts[:, k]) for k in range(3)], 1)


def fly(rng, refs: np.ndarray, accel: np.ndarray, gust_ms: float = 1.5) -> np.ndarray:
    """Fly references ``refs`` (N, T, 3) together: true positions (N, T, 3). ``accel`` (N,) is each
    vehicle's acceleration limit. The autopilot's command is the reference velocity plus half the
    position error; gusts (time constant 5 s, vertical at 0.3x) push each vehicle before it reacts."""
    n, steps, _ = refs.shape
    vref = np.gradient(refs, DT, axis=1)
    pos, vel = refs[:, 0].copy(), vref[:, 0].copy()
    gust = np.zeros((n, 3))
    lim = (np.asarray(accel, float) * DT)[:, None]
    shape = np.array([1.0, 1.0, 0.3])
    out = np.empty_like(refs)
    a, b = DT / 5.0, gust_ms * np.sqrt(2 * DT / 5.0)
    for k in range(steps):
        dv = vref[:, k] + 0.5 * (refs[:, k] - pos) - vel
        norm = np.linalg.norm(dv, axis=1, keepdims=True)
        vel = vel + dv * np.minimum(1.0, lim / np.maximum(norm, 1e-9))
        gust += -gust * a + b * rng.standard_normal((n, 3)) * shape
        pos = pos + (vel + 0.3 * gust) * DT
        out[:, k] = pos
    return out


__all__ = ["ACCEL", "DT", "FOR_VEHICLE", "PATTERNS", "SPEEDS", "fly", "reference", "speed_for"]
