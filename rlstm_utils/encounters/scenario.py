"""Encounter scenarios: UAV missions with planned close encounters and near misses, and their truth.

Every UAV flies a timed plan on one common clock: an approach leg, a turn
30-50 s before its encounter, a straight leg through the encounter point, a
departure. Its autopilot follows the plan with limited acceleration while gusts
push it off (as :mod:`rlstm_utils.data.simulate`); ADS-B OUT is
:func:`rlstm_utils.data.simulate._broadcast` (2-3 s jittered broadcasts, lost
messages, correlated GNSS noise, barometric noise). Each planned pair is either

* a **conflict**: crossing paths with a planned miss of 0-20 m horizontally and
  0-6 m vertically (some with one UAV descending or climbing into the other's level);
* a **near miss**: a horizontal miss of 90-160 m at the same level, or a crossing
  with 35-55 m of vertical separation;

and the distractors fly in formation (side by side 350-500 m apart, or stacked
80-100 m apart), turning together, never close. Sites lie ``spacing_m`` apart and
encounters are staggered in time.

The truth is computed from the true positions (0.2 s) of every pair, planned
or not: whether separation is lost (horizontal < 50 m *and* vertical < 15 m),
from when to when, and the closest approach (the most severe point, the
minimum of max(h / 50 m, v / 15 m)).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..data import geo
from ..data.simulate import CENTRE, SimConfig, _broadcast
from ..feeds.sbs import DEFAULT_BASE, hex_idents, write_sbs
from ..surveillance.conflicts import iso

DT = 0.2


@dataclass(frozen=True)
class EncounterConfig:
    sim: SimConfig = field(default_factory=SimConfig)
    spacing_m: float = 3000.0        # distance between encounter sites
    first_s: float = 120.0           # time of the first encounter
    stagger_s: float = 25.0          # between successive encounters
    approach_s: tuple = (80.0, 120.0)
    depart_s: tuple = (40.0, 70.0)
    formation_m: tuple = (350.0, 500.0)  # distractors side by side, this far apart
    stacked_m: tuple = (80.0, 100.0)     # or one above the other
    min_h_m: float = 50.0
    min_v_m: float = 15.0


def _plan(rng, centre, t_enc, heading, speed, z, cfg, turn=None, climb=None):
    """Timed waypoints (times, xyz) through ``centre`` at ``t_enc`` with ``heading`` and ``speed``."""
    v = speed * np.array([np.cos(heading), np.sin(heading), 0.0])
    t_turn = rng.uniform(30, 50) if turn is None else turn[0]
    delta = rng.choice([-1, 1]) * rng.uniform(np.radians(15), np.radians(45)) if turn is None else turn[1]
    c, s = np.cos(delta), np.sin(delta)
    v0 = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], 0.0])
    approach, depart = rng.uniform(*cfg.approach_s), rng.uniform(*cfg.depart_s)
    p_enc = np.array([*centre, z])
    w1 = p_enc - v * t_turn
    w0 = w1 - v0 * (approach - t_turn)
    times = np.array([t_enc - approach, t_enc - t_turn, t_enc, t_enc + depart])
    pts = np.stack([w0, w1, p_enc, p_enc + v * depart])
    ztimes, zs = times, pts[:, 2]
    if climb is not None:   # reach the encounter level from climb metres away, 30 to 10 s before
        ztimes = np.array([times[0], t_enc - 30, t_enc - 10, times[-1]])
        zs = np.array([z + climb, z + climb, z, z])
    return times, pts, ztimes, zs


def _fly(rng, plan, vehicle, cfg):
    """Follow the timed plan: truth times (on the common 0.2 s grid) and ENU positions."""
    times, pts, ztimes, zs = plan
    t = np.arange(np.ceil(times[0] / DT), np.floor(times[-1] / DT) + 1) * DT
    ref = np.stack([np.interp(t, times, pts[:, 0]), np.interp(t, times, pts[:, 1]),
                    np.interp(t, ztimes, zs)], 1)
    vref = np.gradient(ref, DT, axis=0)
    acc = 3.0 if vehicle == "multirotor" else 2.0
    pos, vel, gust = ref[0].copy(), vref[0].copy(), np.zeros(3)
    out = np.empty_like(ref)
    for k in range(len(t)):
        dv = vref[k] + 0.5 * (ref[k] - pos) - vel
        dv *= min(1.0, acc * DT / max(np.linalg.norm(dv), 1e-9))
        vel = vel + dv
        gust += -gust * DT / 5.0 + cfg.sim.gust_ms * np.sqrt(2 * DT / 5.0) * rng.standard_normal(3) * [1, 1, 0.3]
        pos = pos + (vel + 0.3 * gust) * DT
        out[k] = pos
    return t, out


def _table(tid, role, vehicle, t, truth, cfg, rng):
    t0 = t[0]
    times, true, meas = _broadcast(rng, t - t0, truth, 10 ** 9, cfg.sim)
    lat0, lon0, alt0 = CENTRE
    lat, lon, _ = geo.enu_to_geodetic(meas[:, 0], meas[:, 1], 0.0, lat0, lon0, alt0)
    lat_t, lon_t, _ = geo.enu_to_geodetic(true[:, 0], true[:, 1], 0.0, lat0, lon0, alt0)
    return pd.DataFrame({"traj_id": tid, "flight_id": tid, "t": times + t0, "lat": lat, "lon": lon,
                         "alt": alt0 + meas[:, 2],
                             "source": "encounters", "vehicle": vehicle, "mission": role,
                             "lat_true": lat_t, "lon_true": lon_t, "alt_true": alt0 + true[:, 2]})


def _speed(rng, vehicle):
    return rng.uniform(8, 14) if vehicle == "multirotor" else rng.uniform(18, 25)


def encounters(seed: int = 0, n_pairs: int = 8, n_distractors: int = 8,
               config: EncounterConfig | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Missions with ``n_pairs`` planned encounters (alternately conflicts and near misses) and
    ``n_distractors`` UAVs in safe formations. Returns (trajectories in the tidy schema with
    ``*_true`` columns and ``t`` in seconds from the scenario start, truth table: see :func:`truth`).

    >>> df, tr = encounters(seed=1, n_pairs=2, n_distractors=2)
    >>> sorted(df.mission.unique()), bool(tr.query("planned == 'conflict'").los.all())
    (['conflict', 'distractor', 'near_miss'], True)
    """
    cfg = config or EncounterConfig()
    rng = np.random.default_rng(seed)
    n_groups = n_pairs + (n_distractors + 1) // 2
    cols = int(np.ceil(np.sqrt(n_groups)))
    sites = [((k % cols - (cols - 1) / 2) * cfg.spacing_m, (k // cols - (cols - 1) / 2) * cfg.spacing_m)
             for k in rng.permutation(n_groups)]
    frames, truths, planned = [], {}, {}
    for k in range(n_groups):
        t_enc = cfg.first_s + k * cfg.stagger_s
        z = rng.uniform(60, 120)
        heading = rng.uniform(0, 2 * np.pi)
        veh = ["multirotor" if rng.random() < 0.6 else "fixed-wing" for _ in range(2)]
        if k < n_pairs:
            role = "conflict" if k % 2 == 0 else "near_miss"
            cross = heading + rng.choice([-1, 1]) * rng.uniform(np.radians(45), np.radians(180))
            va = _speed(rng, veh[0]) * np.array([np.cos(heading), np.sin(heading)])
            vb = _speed(rng, veh[1]) * np.array([np.cos(cross), np.sin(cross)])
            rel = (va - vb) / np.linalg.norm(va - vb)
            normal = np.array([-rel[1], rel[0]])
            vertical = role == "near_miss" and k % 4 == 3
            miss = rng.uniform(0, 20) if role == "conflict" or vertical else rng.uniform(90, 160)
            dz = rng.uniform(35, 55) if vertical else rng.uniform(0, 6)
            climb = rng.choice([-1, 1]) * rng.uniform(20, 40) if role == "conflict" and k % 4 == 2 else None
            specs = [(va, normal * miss / 2, z, None), (vb, -normal * miss / 2, z + dz, climb)]
            names = [f"{'c' if role == 'conflict' else 'n'}{k:02d}{x}" for x in "ab"]
        else:
            role = "distractor"
            v = _speed(rng, "multirotor") * np.array([np.cos(heading), np.sin(heading)])
            side = np.array([-v[1], v[0]]) / np.linalg.norm(v)
            stacked = rng.random() < 0.5
            off = side * (0.0 if stacked else rng.uniform(*cfg.formation_m))
            dz = rng.uniform(*cfg.stacked_m) if stacked else 0.0
            veh = ["multirotor", "multirotor"]
            specs = [(v, off / 2, z, None), (v, -off / 2, z + dz, None)]
            j = k - n_pairs
            names = [f"d{2 * j:02d}", f"d{2 * j + 1:02d}"]
            if 2 * j + 1 >= n_distractors:     # an odd count: the last one flies alone
                specs, names = specs[:1], names[:1]
        turn = (rng.uniform(30, 50), rng.choice([-1, 1]) * rng.uniform(np.radians(15), np.radians(45)))
        for (v, offset, zz, climb), name, vehicle in zip(specs, names, veh):
            sp = np.linalg.norm(v)
            plan = _plan(rng, np.asarray(sites[k]) + offset, t_enc, np.arctan2(v[1], v[0]), sp, zz, cfg,
                         turn=turn if role == "distractor" else None, climb=climb)
            t, truth_pos = _fly(rng, plan, vehicle, cfg)
            truths[name] = (t, truth_pos)
            frames.append(_table(name, role, vehicle, t, truth_pos, cfg, rng))
        if len(names) == 2:
            planned[tuple(names)] = role
    df = pd.concat(frames, ignore_index=True)
    return df, truth(truths, planned, cfg.min_h_m, cfg.min_v_m)


def truth(truths: dict, planned: dict, min_h: float = 50.0, min_v: float = 15.0) -> pd.DataFrame:
    """One row per pair that was planned, lost separation or came within 3x the minima:
    ``a``, ``b``, ``a_hex``, ``b_hex``, ``planned`` (conflict / near_miss / distractor / none),
    ``los`` and its ``los_start``, ``los_end``, the closest approach ``t_cpa`` and the
    separations then ``h_cpa_m``, ``v_cpa_m`` (times in seconds from the scenario start)."""
    names = sorted(truths)
    idents = hex_idents(names)
    rows = []
    for i, a in enumerate(names):
        ta, pa = truths[a]
        for b in names[i + 1:]:
            tb, pb = truths[b]
            lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
            role = planned.get((a, b)) or planned.get((b, a)) or "none"
            if hi <= lo:
                continue
            ia = np.round((np.arange(round(lo / DT), round(hi / DT) + 1) * DT - ta[0]) / DT).astype(int)
            ib = ia + round((ta[0] - tb[0]) / DT)
            ok = (ia >= 0) & (ia < len(ta)) & (ib >= 0) & (ib < len(tb))
            ia, ib = ia[ok], ib[ok]
            h = np.hypot(*(pa[ia, :2] - pb[ib, :2]).T)
            v = np.abs(pa[ia, 2] - pb[ib, 2])
            sev = np.maximum(h / min_h, v / min_v)
            k = int(np.argmin(sev))
            if role == "none" and sev[k] >= 3:
                continue
            los = sev < 1
            t = ta[ia]
            rows.append({"a": a, "b": b, "a_hex": idents[a], "b_hex": idents[b], "planned": role,
                         "los": bool(los.any()),
                             "los_start": float(t[los][0]) if los.any() else np.nan,
                             "los_end": float(t[los][-1]) if los.any() else np.nan,
                             "t_cpa": float(t[k]), "h_cpa_m": float(h[k]), "v_cpa_m": float(v[k])})
    return pd.DataFrame(rows, columns=["a", "b", "a_hex", "b_hex", "planned", "los", "los_start", "los_end",
                                       "t_cpa", "h_cpa_m", "v_cpa_m"])


def score(alerts, truth_table: pd.DataFrame, base=DEFAULT_BASE, warning_s: float = 15.0,
          before_s: float = 120.0) -> tuple[dict, pd.DataFrame]:
    """Alerts (records as the alert book writes them) against the truth.

    A loss of separation is *alerted* if its pair had a new or update alert between
    ``before_s`` before its start and its closest approach; its warning time is the
    closest approach minus the first such alert. An alert encounter (a ``new``
    record) that matches no loss of separation is a *false alert*. Returns the
    totals and one row per loss of separation.
    """
    al = pd.DataFrame(list(alerts), columns=["t", "a", "b", "state"])
    t0 = base.timestamp()
    al["ts"] = pd.to_datetime(al.t, utc=True).map(lambda x: x.timestamp()) - t0 if len(al) else []
    al["pair"] = [tuple(sorted(p)) for p in zip(al.a, al.b)]
    los = truth_table[truth_table.los].copy()
    los["pair"] = [tuple(sorted(p)) for p in zip(los.a_hex, los.b_hex)]
    first = []
    for _, r in los.iterrows():
        m = (al.pair == r.pair) & al.state.isin(["new", "update"]) & (al.ts >= r.los_start - before_s) \
            & (al.ts <= r.t_cpa)
        first.append(al.ts[m].min() if m.any() else np.nan)
    los["first_alert"] = first
    los["warning_s"] = los.t_cpa - los.first_alert
    matched = 0
    new = al[al.state == "new"]
    for _, r in new.iterrows():
        m = (los.pair == r.pair) & (r.ts >= los.los_start - before_s) & (r.ts <= los.los_end)
        matched += bool(m.any())
    w = los.warning_s.dropna()
    totals = {"losses": len(los), "alerted": int(los.first_alert.notna().sum()),
                  "recall": float(los.first_alert.notna().mean()) if len(los) else float("nan"),
                  "alerted_by_warning": int((los.warning_s >= warning_s).sum()),
                  "warning_s_min": float(w.min()) if len(w) else None,
                  "warning_s_median": float(w.median()) if len(w) else None,
                  "alert_encounters": len(new), "false_alerts": int(len(new) - matched)}
    los["t_cpa_iso"] = [iso(t0 + t) for t in los.t_cpa]
    return totals, los.drop(columns=["pair"])


def write(out_csv, seed: int = 0, sbs_path=None, n_pairs: int = 8, n_distractors: int = 8) -> dict:
    """``simulate --scenario encounters``: the trajectories CSV, ``<stem>_truth.csv`` beside it and,
    optionally, SBS text. Returns the paths written and the counts."""
    out_csv = Path(out_csv)
    out_csv.parent.mkdir(parents=True, exist_ok=True)
    df, truth = encounters(seed, n_pairs, n_distractors)
    df.to_csv(out_csv, index=False)
    truth_csv = out_csv.with_name(out_csv.stem + "_truth.csv")
    truth.to_csv(truth_csv, index=False)
    info = {"csv": str(out_csv), "truth": str(truth_csv), "reports": len(df), "uavs": int(df.traj_id.nunique()),
                "losses": int(truth.los.sum())}
    if sbs_path is not None:
        info["sbs"], info["sbs_lines"] = str(sbs_path), write_sbs(df, sbs_path)
    return info

__all__ = ["EncounterConfig", "encounters", "score", "truth", "write"]
