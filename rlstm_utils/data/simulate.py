"""``uav-sim``: a seeded synthetic UAV ADS-B generator with known ground truth.

Each trajectory is one mission of one vehicle in a few-km airspace centred at
36 N (where one degree of longitude is the paper's 89.9 km):

* **multirotor**: waypoint legs, hovers, climbs and descents, survey lanes;
* **fixed-wing**: waypoint legs, loiter circles (either direction), climbs.

The vehicle tracks its plan with limited acceleration while wind (mean plus
Ornstein-Uhlenbeck gusts) pushes it off; the truth is integrated at 0.2 s.
ADS-B OUT then broadcasts every 2-3 s (uniform jitter), loses some messages,
and reports GNSS positions with a few metres of correlated horizontal noise
and barometric altitude with its own noise (optionally in 25 ft steps).

Columns: the tidy schema (``t`` s, ``lat``/``lon`` deg, ``alt`` m) plus
``vehicle``, ``mission`` and the noise-free ``lat_true, lon_true, alt_true``.

>>> df = simulate(n_trajectories=2, seed=1)
>>> sorted(df.traj_id.unique())
['sim-000', 'sim-001']
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from . import geo

CENTRE = (36.0, 120.0, 0.0)  # lat, lon (deg), ground level (m)
FEET = 0.3048


@dataclass(frozen=True)
class SimConfig:
    airspace_m: float = 3000.0        # half-width of the square airspace
    interval_s: tuple = (2.0, 3.0)    # ADS-B broadcast interval, uniform
    p_lost: float = 0.05              # probability a broadcast is lost
    gnss_sigma_m: float = 2.5         # horizontal GNSS noise (per axis)
    gnss_tau_s: float = 10.0          # correlation time of the GNSS error
    baro_sigma_m: float = 1.0         # barometric noise
    alt_step_ft: float = 0.0          # 25.0 quantises altitude as ADS-B does
    wind_ms: float = 4.0              # mean wind speed
    gust_ms: float = 1.5              # gust standard deviation
    points: tuple = (26, 121)         # broadcast points per trajectory [lo, hi)
    dt: float = 0.2                   # truth integration step


def _plan(rng, vehicle, cfg):
    """A list of (kind, params) segments; positions in local metres."""
    a = cfg.airspace_m
    start = np.array([*rng.uniform(-a, a, 2), rng.uniform(40, 120)])
    segs = []
    kinds = (["leg", "leg", "hover", "climb", "survey"] if vehicle == "multirotor"
             else ["leg", "leg", "loiter", "climb"])
    for _ in range(6):
        kind = rng.choice(kinds)
        if kind == "leg":
            segs.append(("leg", dict(to=np.array([*rng.uniform(-a, a, 2), rng.uniform(40, 150)]))))
        elif kind == "hover":
            segs.append(("hover", dict(duration=rng.uniform(10, 40))))
        elif kind == "climb":
            segs.append(("climb", dict(dz=rng.choice([-1, 1]) * rng.uniform(20, 60))))
        elif kind == "survey":
            segs.append(("survey", dict(lanes=int(rng.integers(2, 5)), length=rng.uniform(200, 600),
                                        spacing=rng.uniform(30, 80), heading=rng.uniform(0, 2 * np.pi))))
        else:
            segs.append(("loiter", dict(radius=rng.uniform(150, 400), turns=rng.uniform(0.7, 1.5),
                                        direction=rng.choice([-1, 1]))))
    return start, segs


def _targets(pos, kind, p, speed):
    """Expand a segment into a list of (waypoint, speed, hold_seconds)."""
    if kind == "leg":
        return [(p["to"], speed, 0.0)]
    if kind == "hover":
        return [(pos.copy(), 0.0, p["duration"])]
    if kind == "climb":
        return [(pos + np.array([0, 0, p["dz"]]), speed * 0.4, 0.0)]
    if kind == "survey":
        u = np.array([np.cos(p["heading"]), np.sin(p["heading"]), 0.0])
        v = np.array([-u[1], u[0], 0.0])
        pts, cur = [], pos.copy()
        for i in range(p["lanes"]):
            cur = cur + u * p["length"] * (1 if i % 2 == 0 else -1)
            pts.append((cur.copy(), speed, 0.0))
            cur = cur + v * p["spacing"]
            pts.append((cur.copy(), speed, 0.0))
        return pts
    # loiter: points around a circle whose centre is one radius to the side
    r, d = p["radius"], p["direction"]
    centre = pos + np.array([r, 0.0, 0.0])
    ang0 = np.pi
    n = max(8, int(p["turns"] * 24))
    return [(centre + np.array([r * np.cos(ang0 + d * 2 * np.pi * p["turns"] * k / n),
                                r * np.sin(ang0 + d * 2 * np.pi * p["turns"] * k / n), 0.0]),
             speed, 0.0) for k in range(1, n + 1)]


def _fly(rng, vehicle, cfg, duration):
    """Integrate the truth: returns times (s) and ENU positions (m)."""
    start, segs = _plan(rng, vehicle, cfg)
    speed = rng.uniform(6, 14) if vehicle == "multirotor" else rng.uniform(18, 28)
    acc = 3.0 if vehicle == "multirotor" else 1.5
    wind = cfg.wind_ms * np.array([*np.array([np.cos(th := rng.uniform(0, 2 * np.pi)), np.sin(th)]), 0.0])
    gust = np.zeros(3)
    pos, vel = start.copy(), np.zeros(3)
    if vehicle == "fixed-wing":
        vel[:2] = speed * np.array([1.0, 0.0])
    queue = []
    for kind, p in segs:
        queue.append((kind, p))
    todo, hold = [], 0.0
    ts, ps = [], []
    t = 0.0
    while t < duration:
        if not todo:
            if not queue:  # plan exhausted: return towards the start
                queue.append(("leg", dict(to=start + rng.uniform(-100, 100, 3) * [1, 1, 0.2])))
            kind, p = queue.pop(0)
            todo = _targets(pos, kind, p, speed)
        target, v_cmd, hold_s = todo[0]
        delta = target - pos
        dist = np.linalg.norm(delta)
        if v_cmd == 0.0:  # hover: hold position
            v_des = delta * 0.5
            hold += cfg.dt
            if hold >= hold_s:
                todo.pop(0)
                hold = 0.0
        else:
            v_des = delta / max(dist, 1e-9) * min(v_cmd, dist * 0.6 + 1.0)
            if vehicle == "fixed-wing":  # cannot slow below stall speed
                v_des = delta / max(dist, 1e-9) * v_cmd
            if dist < (5.0 if vehicle == "multirotor" else 25.0):
                todo.pop(0)
        dv = v_des - vel
        dv *= min(1.0, acc * cfg.dt / max(np.linalg.norm(dv), 1e-9))
        vel = vel + dv
        gust += -gust * cfg.dt / 5.0 + cfg.gust_ms * np.sqrt(2 * cfg.dt / 5.0) * rng.standard_normal(3) * [1, 1, 0.3]
        # the autopilot cancels the mean wind; gusts push the vehicle before it reacts
        pos = pos + (vel + 0.3 * gust + 0.05 * wind) * cfg.dt
        pos[2] = max(pos[2], 10.0)
        ts.append(t)
        ps.append(pos.copy())
        t += cfg.dt
    return np.array(ts), np.array(ps)


def _broadcast(rng, ts, ps, n_points, cfg):
    """ADS-B OUT: jittered broadcast times, lost messages, sensor noise."""
    times, tt = [], rng.uniform(0, 2)
    while len(times) < n_points and tt < ts[-1]:
        if rng.random() >= cfg.p_lost:
            times.append(tt)
        tt += rng.uniform(*cfg.interval_s)
    times = np.array(times)
    idx = np.clip(np.searchsorted(ts, times), 0, len(ts) - 1)
    truth = ps[idx]
    # horizontal GNSS error: first-order Gauss-Markov process
    err = np.zeros((len(times), 2))
    e = rng.standard_normal(2) * cfg.gnss_sigma_m
    for k in range(len(times)):
        if k:
            phi = np.exp(-(times[k] - times[k - 1]) / cfg.gnss_tau_s)
            e = phi * e + np.sqrt(1 - phi ** 2) * cfg.gnss_sigma_m * rng.standard_normal(2)
        err[k] = e
    meas = truth.copy()
    meas[:, :2] += err
    meas[:, 2] += cfg.baro_sigma_m * rng.standard_normal(len(times))
    if cfg.alt_step_ft > 0:
        step = cfg.alt_step_ft * FEET
        meas[:, 2] = np.round(meas[:, 2] / step) * step
    return times, truth, meas


def simulate(n_trajectories: int = 74, seed: int = 0, config: SimConfig | None = None,
             extra_test: int = 0) -> pd.DataFrame:
    """Generate ``n_trajectories`` missions, deterministically from ``seed``.

    Each mission is its own flight (``flight_id == traj_id``). Lengths are
    drawn in ``config.points`` so every trajectory qualifies for the test set
    (> 25 points) as the paper's corpus does. ``extra_test`` more missions
    (``sim-074``, ...) come from a second random stream, so the first
    ``n_trajectories`` are the same with or without them; they are flagged
    ``test_only`` (the split holds them out: the extended test set only).
    """
    cfg = config or SimConfig()
    frames = [_missions(np.random.default_rng(seed), range(n_trajectories), cfg, test_only=False)]
    if extra_test:
        rng = np.random.default_rng([seed, 1])            # a stream of its own
        frames.append(_missions(rng, range(n_trajectories, n_trajectories + extra_test), cfg, test_only=True))
    return pd.concat(frames, ignore_index=True)


def _missions(rng, numbers, cfg: SimConfig, test_only: bool) -> pd.DataFrame:
    lat0, lon0, alt0 = CENTRE
    frames = []
    for i in numbers:
        vehicle = "multirotor" if rng.random() < 0.5 else "fixed-wing"
        n_points = int(rng.integers(*cfg.points))
        ts, ps = _fly(rng, vehicle, cfg, duration=n_points * 2.6 / (1 - cfg.p_lost) + 10)
        times, truth, meas = _broadcast(rng, ts, ps, n_points, cfg)
        # horizontal position from the local frame; altitude is the (barometric) height itself
        lat, lon, _ = geo.enu_to_geodetic(meas[:, 0], meas[:, 1], 0.0, lat0, lon0, alt0)
        lat_t, lon_t, _ = geo.enu_to_geodetic(truth[:, 0], truth[:, 1], 0.0, lat0, lon0, alt0)
        alt, alt_t = alt0 + meas[:, 2], alt0 + truth[:, 2]
        tid = f"sim-{i:03d}"
        frames.append(pd.DataFrame(dict(
            traj_id=tid, flight_id=tid, t=times, lat=lat, lon=lon, alt=alt,
            source="uav-sim", vehicle=vehicle, lat_true=lat_t, lon_true=lon_t, alt_true=alt_t,
            test_only=test_only)))
    return pd.concat(frames, ignore_index=True)
