"""A seeded, parametric model of UAV encounters, drawn by the thousand, with the truth of every one.

Each encounter is two UAVs, each flying one of the patterns of :mod:`rlstm_utils.data.patterns`
(survey lanes, orbit, line inspection, delivery, hover and reposition, transit), placed so that
the encounter happens *inside* the patterns: a moment ``t_a`` of the first flight and ``t_b`` of
the second (each 120-200 s into a 260 s flight) are made simultaneous, and the second flight is
rotated (relative heading 0-360 deg) and moved so that, at that moment, it lies at the drawn miss
vector from the first. Four kinds, drawn with these weights:

============== ======= ===================================================================================
``conflict``   0.40    miss 0-45 m horizontally and 0-12 m vertically: separation (50 m, 15 m) is lost
``near``       0.30    a near miss: 55-150 m at 0-12 m, or 0-45 m at 18-45 m vertically (the allowed zone)
``clear``      0.15    150-400 m apart at that moment
``neighbours`` 0.15    two UAVs flying the same pattern side by side, 300-1000 m apart, or stacked
                       80-150 m above each other: steady neighbours that must never alert
============== ======= ===================================================================================

Because the flights move, the true closest approach can only be closer than the drawn miss: the
truth (:func:`.scenario.truth`, from the 0.2 s true positions) says what happened, and a near miss
may be a loss of separation. Vehicles: multirotor (5-20 m/s; 3-10 m/s inspecting) or, with
probability 0.35, fixed wing (15-35 m/s; transit, survey, orbit, delivery). Each flight broadcasts
ADS-B (:func:`rlstm_utils.data.simulate._broadcast`) with its own mean report interval (1-5 s,
jittered +-20 %), message loss (0-15 %), GNSS noise (1.5-4 m per axis, correlated over 10 s) and
barometric noise (0.5-2 m).

Encounters fly in *waves* of up to 25 at once, at sites 16 km apart on a 5 x 5 grid (no flight
reaches within 2 km of another site's), one wave after another on one feed clock: 1,000
encounters are about 4.7 hours of feed with 50 UAVs aloft at a time. Seeds make the sets:
training, validation and test sets come from disjoint seeds (:data:`SEEDS`); the test seeds are
used once, to report.

>>> df, truth = draw(4, seed=5)
>>> len(truth), sorted(df.columns)[:3], bool(truth.encounter.is_unique)
(4, ['alt', 'alt_true', 'encounter'], True)
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from ..data import geo, patterns
from ..data.simulate import CENTRE, SimConfig, _broadcast
from ..feeds.sbs import hex_idents
from . import scenario

KINDS = {"conflict": 0.40, "near": 0.30, "clear": 0.15, "neighbours": 0.15}
SEEDS = {"train": range(1000, 1100), "validation": (2001, 2002), "test": (3001, 3002)}   # disjoint, by design


@dataclass(frozen=True)
class EncounterModel:
    duration_s: float = 260.0            # each flight
    moment_s: tuple = (120.0, 200.0)     # the encounter moment within each flight
    fixed_wing: float = 0.35             # probability a UAV is a fixed wing
    conflict_m: tuple = ((0.0, 45.0), (0.0, 12.0))     # (horizontal, vertical) miss ranges
    near_m: tuple = (((55.0, 150.0), (0.0, 12.0)), ((0.0, 45.0), (18.0, 45.0)))
    clear_m: tuple = (150.0, 400.0)
    beside_m: tuple = (300.0, 1000.0)    # neighbours side by side ...
    stacked_m: tuple = (80.0, 150.0)     # ... or one above the other
    interval_s: tuple = (1.0, 5.0)       # mean ADS-B report interval, per flight
    p_lost: tuple = (0.0, 0.15)
    gnss_sigma_m: tuple = (1.5, 4.0)
    baro_sigma_m: tuple = (0.5, 2.0)
    per_wave: int = 25
    spacing_m: float = 16_000.0
    wave_gap_s: float = 90.0             # between one wave's last flight and the next wave's first
    min_h_m: float = 50.0
    min_v_m: float = 15.0


def _miss(rng, kind: str, m: EncounterModel) -> tuple[float, float]:
    if kind == "conflict":
        (h, v) = m.conflict_m
    elif kind == "near":
        h, v = m.near_m[int(rng.integers(2))]
    else:
        h, v = m.clear_m, m.conflict_m[1]
    return float(rng.uniform(*h)), float(rng.uniform(*v)) * rng.choice([-1, 1])


def _rotate(xyz: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = xyz.copy()
    out[..., 0], out[..., 1] = c * xyz[..., 0] - s * xyz[..., 1], s * xyz[..., 0] + c * xyz[..., 1]
    return out


def _design(rng, m: EncounterModel) -> dict:
    """One encounter's drawn parameters (no flight yet)."""
    kind = rng.choice(list(KINDS), p=list(KINDS.values()))
    out = {"kind": str(kind)}
    for side in "ab":
        vehicle = "fixed-wing" if rng.random() < m.fixed_wing else "multirotor"
        pattern = rng.choice(patterns.FOR_VEHICLE[vehicle])
        if side == "b" and kind == "neighbours":
            vehicle, pattern = out["vehicle_a"], out["pattern_a"]
        out[f"vehicle_{side}"], out[f"pattern_{side}"] = vehicle, str(pattern)
        out[f"speed_{side}"] = patterns.speed_for(rng, vehicle, str(pattern))
        out[f"moment_{side}"] = float(rng.uniform(*m.moment_s))
        out[f"heading_{side}"] = float(rng.uniform(0, 2 * np.pi))
        out[f"seed_{side}"] = int(rng.integers(2 ** 31))
    if kind == "neighbours":                   # the same mission flown twice, offset
        for k in ("speed", "moment", "heading", "seed"):
            out[f"{k}_b"] = out[f"{k}_a"]
        stacked = rng.random() < 0.5
        out["miss_h_m"] = float(rng.uniform(0, 30) if stacked else rng.uniform(*m.beside_m))
        out["miss_v_m"] = float(rng.uniform(*m.stacked_m) if stacked else rng.uniform(-5, 5))
    else:
        out["miss_h_m"], out["miss_v_m"] = _miss(rng, str(kind), m)
    out["miss_bearing"] = float(rng.uniform(0, 2 * np.pi))
    return out


def _place(truth_a, truth_b, d: dict, site) -> tuple[np.ndarray, np.ndarray]:
    """Rotate each flight by its heading and move it so that, at the encounter moment, the first is
    at ``site`` and the second at the drawn miss from it; lift both if the second would fly below 10 m."""
    ka, kb = (round(d[f"moment_{s}"] / patterns.DT) for s in "ab")
    a = _rotate(truth_a, d["heading_a"])
    b = _rotate(truth_b, d["heading_b"])
    a[:, :2] += np.asarray(site) - a[ka, :2]
    miss = d["miss_h_m"] * np.array([np.cos(d["miss_bearing"]), np.sin(d["miss_bearing"])])
    b[:, :2] += a[ka, :2] + miss - b[kb, :2]
    b[:, 2] += a[ka, 2] + d["miss_v_m"] - b[kb, 2]
    lift = max(0.0, 10.0 - b[:, 2].min())
    a[:, 2] += lift
    b[:, 2] += lift
    return a, b


def _broadcast_table(rng, name, t0, truth, vehicle, pattern, m: EncounterModel) -> pd.DataFrame:
    mean = rng.uniform(*m.interval_s)
    cfg = replace(SimConfig(), interval_s=(0.8 * mean, 1.2 * mean), p_lost=rng.uniform(*m.p_lost),
                  gnss_sigma_m=rng.uniform(*m.gnss_sigma_m), baro_sigma_m=rng.uniform(*m.baro_sigma_m))
    ts = np.arange(len(truth)) * patterns.DT
    times, true, meas = _broadcast(rng, ts, truth, 10 ** 9, cfg)
    lat0, lon0, alt0 = CENTRE
    lat, lon, _ = geo.enu_to_geodetic(meas[:, 0], meas[:, 1], 0.0, lat0, lon0, alt0)
    lat_t, lon_t, _ = geo.enu_to_geodetic(true[:, 0], true[:, 1], 0.0, lat0, lon0, alt0)
    return pd.DataFrame({"traj_id": name, "flight_id": name, "t": t0 + times, "lat": lat, "lon": lon,
                         "alt": alt0 + meas[:, 2], "source": "encounter-model", "vehicle": vehicle,
                         "mission": pattern, "lat_true": lat_t, "lon_true": lon_t, "alt_true": alt0 + true[:, 2],
                         "interval_s": round(mean, 2)})


def _sites(m: EncounterModel) -> np.ndarray:
    side = int(np.ceil(np.sqrt(m.per_wave)))
    k = np.arange(m.per_wave)
    return np.stack([(k % side - (side - 1) / 2), (k // side - (side - 1) / 2)], 1) * m.spacing_m


def _check_apart(flights: list, m: EncounterModel) -> None:
    """No two flights of different encounters of a wave ever come within 2 km (every 2 s)."""
    step = round(2.0 / patterns.DT)
    for i, (ei, ti, pi) in enumerate(flights):
        for ej, tj, pj in flights[i + 1:]:
            if ei == ej:
                continue
            lo, hi = max(ti, tj), min(ti + (len(pi) - 1) * patterns.DT, tj + (len(pj) - 1) * patterns.DT)
            if hi <= lo:
                continue
            ki = np.arange(round((lo - ti) / patterns.DT), round((hi - ti) / patterns.DT) + 1, step)
            kj = ki + round((ti - tj) / patterns.DT)
            d = np.hypot(*(pi[ki, :2] - pj[kj, :2]).T).min()
            if d < 2000.0:
                raise RuntimeError(f"encounters {ei} and {ej} come within {d:.0f} m: the sites are too close")


def draw(n: int, seed: int, model: EncounterModel | None = None, paths: dict | None = None
         ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``n`` encounters from ``seed``: (the broadcast reports in the tidy schema with ``*_true`` columns,
    ``t`` in seconds on one feed clock, and ``encounter``; one truth row per encounter: its drawn
    parameters and :func:`.scenario.truth`'s columns for the pair). A dict given as ``paths`` receives
    each flight's true path, ``name -> (times, ENU xyz)`` on the 0.2 s grid."""
    m = model or EncounterModel()
    rng = np.random.default_rng(seed)
    designs = [_design(rng, m) for _ in range(n)]
    sites = _sites(m)
    before = m.moment_s[1]
    wave_s = before + (m.duration_s - m.moment_s[0]) + m.wave_gap_s
    names = [f"e{seed}-{i:04d}{s}" for i in range(n) for s in "ab"]
    idents = hex_idents(names)
    frames, rows = [], []
    for w0 in range(0, n, m.per_wave):
        wave = designs[w0:w0 + m.per_wave]
        refs = []
        for d in wave:
            for s in "ab":
                refs.append(patterns.reference(np.random.default_rng(d[f"seed_{s}"]), d[f"pattern_{s}"],
                                               d[f"vehicle_{s}"], d[f"speed_{s}"], m.duration_s))
        accel = [patterns.ACCEL[d[f"vehicle_{s}"]] for d in wave for s in "ab"]
        flown = patterns.fly(rng, np.stack(refs), np.asarray(accel))
        t_meet = w0 // m.per_wave * wave_s + before         # the wave's encounter moment, on the feed clock
        flights = []
        for k, d in enumerate(wave):
            e = w0 + k
            a, b = _place(flown[2 * k], flown[2 * k + 1], d, sites[k])
            truths = {}
            for s, xyz in zip("ab", (a, b)):
                name = f"e{seed}-{e:04d}{s}"
                t0 = t_meet - round(d[f"moment_{s}"] / patterns.DT) * patterns.DT    # on the common 0.2 s grid
                frames.append(_broadcast_table(rng, name, t0, xyz, d[f"vehicle_{s}"], d[f"pattern_{s}"], m)
                              .assign(encounter=e))
                truths[name] = (t0 + np.arange(len(xyz)) * patterns.DT, xyz)
                if paths is not None:
                    paths[name] = truths[name]
                flights.append((e, t0, xyz))
            pair = tuple(truths)
            tr = scenario.truth(truths, {pair: d["kind"]}, m.min_h_m, m.min_v_m)
            row = tr[(tr.a == pair[0]) & (tr.b == pair[1])].iloc[0].to_dict()
            row.update(a_hex=idents[pair[0]], b_hex=idents[pair[1]])
            rows.append({"encounter": e, **{k: v for k, v in d.items() if not k.startswith(("seed_", "heading_"))},
                         **row})
        _check_apart(flights, m)
    truth = pd.DataFrame(rows).drop(columns=["planned"])
    return pd.concat(frames, ignore_index=True), truth.rename(columns={"kind": "planned"})


__all__ = ["KINDS", "SEEDS", "EncounterModel", "draw"]
