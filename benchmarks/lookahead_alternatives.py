"""Two ways to fix the look-ahead network's weak cells, tried on validation flights only (no test seed is read).

The network's early-stopping seeds (:data:`rlstm_utils.encounters.lookahead_training.STOP_SEEDS`, 1090-1099, 25
encounters each) are split by seed: 1090-1094 fit, 1095-1097 calibrate, 1098-1099 check. On every window
the service would show the network (15 reports or more, up to 128), both it and the Kalman filter (its
last 15 reports) predict 10-120 s ahead; the errors are against the true positions.

1. **A gate** handing straight windows to the Kalman filter from a look-ahead on (``gate.csv``): straightness
   (net displacement over path length of the window's last 30 reports) above ``s``, look-ahead at least
   ``from_s``; the prediction there is ``alpha`` x the network's + (1 - alpha) x the filter's. Mean 3D error
   per pattern as a ratio to the filter's, and over all patterns as a ratio to the network's alone.
2. **A scale that sees more of the track** for the 90 % region (``scale.csv``): log horizontal error
   regressed on the network-filter disagreement, speed and straightness (fit seeds), one conformal factor
   (calibration seeds), coverage per pattern (check seeds); beside it one constant radius, and the same
   regression with a factor per cell of speed x straightness (a Mondrian split).

    python benchmarks/lookahead_alternatives.py [--per-seed 25] [--out reports/results/encounters/alternatives]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

from rlstm_utils.core.provenance import code_version
from rlstm_utils.data import geo
from rlstm_utils.encounters import lookahead_training
from rlstm_utils.predictors.lookahead import PRIOR_POINTS, WINDOW
from rlstm_utils.surveillance import predict

LAGS = np.array([10.0, 20.0, 30.0, 45.0, 60.0, 90.0, 120.0])
FIT, CAL = range(1090, 1095), range(1095, 1098)          # the rest of STOP_SEEDS checks


def windows(per_seed: int) -> pd.DataFrame:
    """One row per (window, look-ahead): both predictors' error vectors (east, north, up) and the features."""
    df = lookahead_training.encounter_flights(list(lookahead_training.STOP_SEEDS), per_seed).reset_index(drop=True)
    net, kf = lookahead_training.load_default(), predict.motion("kf")
    truth = {tid: (g.t.to_numpy(float), g[["lat_true", "lon_true", "alt_true"]].to_numpy(float))
             for tid, g in df.groupby("traj_id", sort=False)}
    seed = {tid: int(tid[1:5]) for tid in truth}
    mission = df.groupby("traj_id").mission.first()
    parts = []
    for w, X, T, rows in predict.online_windows(df, WINDOW, PRIOR_POINTS):
        tau = np.broadcast_to(LAGS, (len(T), len(LAGS)))
        p_net = net.predict_at(X, T, tau)
        p_kf = kf.predict_at(X[:, -predict.WINDOW:], T[:, -predict.WINDOW:], tau)
        traj = df.traj_id.to_numpy()[rows]
        target = np.full(p_net.shape, np.nan)
        for tid in np.unique(traj):
            t, v = truth[tid]
            k, tf = traj == tid, T[traj == tid, -1:] + LAGS
            for c in range(3):
                target[k, :, c] = np.where(tf <= t[-1], np.interp(tf, t, v[:, c]), np.nan)
        err = [np.stack(geo.geodetic_to_enu(*(p[..., c] for c in range(3)), *(target[..., c] for c in range(3))), -1)
               for p in (p_net, p_kf)]
        e, n, _ = geo.geodetic_to_enu(*(p_net[..., c] for c in range(3)), *(p_kf[..., c] for c in range(3)))
        last = X[:, -min(w, 30):]
        le, ln, _ = geo.geodetic_to_enu(last[..., 0], last[..., 1], last[..., 2], last[:, -1:, 0], last[:, -1:, 1],
                                        last[:, -1:, 2])
        path = np.hypot(np.diff(le, axis=1), np.diff(ln, axis=1)).sum(1)
        per_window = {"straight": np.hypot(le[:, 0], ln[:, 0]) / np.maximum(path, 1e-6),
                      "speed": path / np.maximum(T[:, -1] - T[:, -min(w, 30)], 1e-6)}
        parts.append(pd.DataFrame({
            "traj_id": np.repeat(traj, len(LAGS)), "lag_s": np.tile(LAGS, len(T)), "disagree_m": np.hypot(e, n).ravel(),
            **{k: np.repeat(v, len(LAGS)) for k, v in per_window.items()},
            **{f"{who}_{c}": err[i][..., j].ravel()
               for i, who in enumerate(("net", "kf")) for j, c in enumerate("enu")}}))
    out = pd.concat(parts, ignore_index=True).dropna().reset_index(drop=True)
    out["seed"], out["mission"] = out.traj_id.map(seed), out.traj_id.map(mission)
    return out


def gate(d: pd.DataFrame) -> pd.DataFrame:
    net, kf = (d[[f"{w}_{c}" for c in "enu"]].to_numpy() for w in ("net", "kf"))
    e_net, e_kf = np.linalg.norm(net, axis=1), np.linalg.norm(kf, axis=1)
    rows = []
    for s in (0.98, 0.99, 0.995, 0.999):
        for from_s in (45.0, 90.0):
            for alpha in (0.0, 0.25, 0.5, 0.75):
                on = ((d.straight > s) & (d.lag_s >= from_s)).to_numpy()
                e = np.where(on, np.linalg.norm(alpha * net + (1 - alpha) * kf, axis=1), e_net)
                t = pd.DataFrame({"mission": d.mission, "lag_s": d.lag_s, "e": e, "kf": e_kf, "net": e_net})
                for key, g in [*t.groupby("mission"), ("all", t)]:
                    m = g.groupby("lag_s")[["e", "kf", "net"]].mean()
                    for lag, r in m.iterrows():
                        rows.append({"straight_above": s, "from_s": from_s, "alpha": alpha, "mission": key,
                                     "lag_s": lag, "to_kf": r.e / r.kf, "to_net": r.e / r.net,
                                     "handed": float(on[g.index.to_numpy()].mean())})
    return pd.DataFrame(rows)


def _features(g: pd.DataFrame) -> np.ndarray:
    ld = np.log1p(g.disagree_m.to_numpy())
    return np.c_[np.ones(len(g)), ld, np.log1p(g.speed.to_numpy()), g.straight.to_numpy(), ld * g.straight.to_numpy()]


def _cell(g: pd.DataFrame) -> np.ndarray:
    return np.digitize(g.speed, [3.0, 9.0, 18.0]) * 4 + np.digitize(g.straight, [0.6, 0.9, 0.99])


def _quantile(r: np.ndarray, level: float = 0.9) -> float:
    r = np.sort(r)
    return float(r[min(len(r) - 1, int(np.ceil(level * (len(r) + 1))) - 1)])


def scale(d: pd.DataFrame) -> pd.DataFrame:
    d = d.assign(eh=np.hypot(d.net_e, d.net_n))
    rows = []
    for lag, g in d.groupby("lag_s"):
        fit, cal, chk = g[g.seed.isin(FIT)], g[g.seed.isin(CAL)], g[~g.seed.isin([*FIT, *CAL])]
        beta, *_ = np.linalg.lstsq(_features(fit), np.log1p(fit.eh), rcond=None)
        s_cal, s_chk = (np.maximum(np.expm1(_features(x) @ beta), 1.0) for x in (cal, chk))
        q = _quantile(cal.eh / s_cal)
        per_cell = {c: _quantile((cal.eh / s_cal)[_cell(cal) == c]) for c in np.unique(_cell(cal))
                    if (_cell(cal) == c).sum() >= 50}
        q_cell = np.array([per_cell.get(c, q) for c in _cell(chk)])
        inside = {"constant": chk.eh <= _quantile(cal.eh), "features": chk.eh <= q * s_chk,
                  "features_by_cell": chk.eh <= q_cell * s_chk}
        for how, ok in inside.items():
            for key, c in [*pd.Series(ok.to_numpy()).groupby(chk.mission.to_numpy()), ("all", ok)]:
                rows.append({"region": how, "mission": key, "lag_s": lag, "n": len(c), "coverage_h": float(np.mean(c))})
    return pd.DataFrame(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-seed", type=int, default=25)
    ap.add_argument("--out", type=Path, default=Path("reports/results/encounters/alternatives"))
    args = ap.parse_args()
    version, t0 = code_version(), time.perf_counter()
    d = windows(args.per_seed)
    args.out.mkdir(parents=True, exist_ok=True)
    g, s = gate(d), scale(d)
    g.to_csv(args.out / "gate.csv", index=False)
    s.to_csv(args.out / "scale.csv", index=False)
    manifest = {**version, "per_seed": args.per_seed, "windows": len(d) // len(LAGS),
                "seeds": list(lookahead_training.STOP_SEEDS), "wall_s": round(time.perf_counter() - t0, 1)}
    (args.out / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    pd.set_option("display.width", 160)
    best = g[(g.mission.isin(["transit", "delivery", "all"])) & (g.lag_s >= 60)]
    print(best.pivot_table(index=["straight_above", "from_s", "alpha"], columns=["mission", "lag_s"],
                           values="to_kf").round(2).to_string())
    print(s.pivot_table(index=["region", "mission"], columns="lag_s", values="coverage_h").round(2).to_string())


if __name__ == "__main__":
    main()
