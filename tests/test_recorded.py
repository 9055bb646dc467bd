"""A recorded collection replayed through follow: its reader, its truth (against a plain loop) and the extra
follow options of operating.record."""
import importlib.util
import itertools
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rlstm_utils.encounters import operating, recorded
from rlstm_utils.feeds import sbs

MIN_H, MIN_V = 9260.0, 304.8
LAT0, LON0 = 46.8, 8.2
M_LAT = 111_200.0                                   # metres per degree of latitude, near enough here
M_LON = M_LAT * np.cos(np.radians(LAT0))


def _flight(name, t0, n, x0, y0, vx, vy, alt, every=10.0, silent=()):
    """A straight flight from (x0, y0) metres east and north of LAT0, LON0 at (vx, vy) m/s, one report every
    ``every`` s, none at the report indices in ``silent``."""
    k = np.array([i for i in range(n) if i not in set(silent)])
    t = t0 + k * every
    x, y = x0 + vx * (t - t0), y0 + vy * (t - t0)
    return pd.DataFrame({"traj_id": name, "flight_id": name, "t": t, "lat": LAT0 + y / M_LAT,
                         "lon": LON0 + x / M_LON, "alt": np.full(len(t), float(alt))})


def _flights():
    return pd.concat([
        _flight("cross_e", 0, 121, -138_000, 0, 230, 0, 11_000),          # at the centre at 600 s
        _flight("cross_n", 3, 121, 0, -138_000, 0, 230, 11_100),           # 100 m above, there at 603 s
        _flight("par_a", 100, 90, -100_000, 30_000, 220, 0, 10_000),
        _flight("par_b", 104, 90, -100_880, 30_000 + 1.5 * MIN_H, 220, 0, 10_000),   # 1.5x the minimum abeam
        _flight("gap_e", 0, 121, -138_000, 60_000, 230, 0, 9_000, silent=range(55, 65)),   # 110 s silent
        _flight("gap_n", 0, 121, 0, -78_000, 0, 230, 9_000),              # would meet gap_e at 600 s
        _flight("level", 0, 121, -60_000, -60_000, 200, 200, 9_000 + MIN_V),   # 1,000 ft above gap_n's level
    ], ignore_index=True)


def _brute(df, dt=5.0, max_gap_s=30.0, k=3.0):
    """A plain loop: each flight interpolated at each multiple of dt between two reports at most max_gap_s
    apart, every pair at every time both are there."""
    pos = {}
    for name, f in df.groupby("traj_id"):
        t, xyz = f.t.to_numpy(), f[["lat", "lon", "alt"]].to_numpy()
        for g in range(int(np.ceil(t[0] / dt)), int(np.floor(t[-1] / dt)) + 1):
            tg = g * dt
            i = np.searchsorted(t, tg, side="right") - 1
            if t[i] == tg:
                pos[name, g] = xyz[i]
            elif i + 1 < len(t) and t[i + 1] - t[i] <= max_gap_s:
                w = (tg - t[i]) / (t[i + 1] - t[i])
                pos[name, g] = xyz[i] + w * (xyz[i + 1] - xyz[i])
    out = {}
    for a, b in itertools.combinations(sorted(df.traj_id.unique()), 2):
        best, loss = None, []
        for (name, g), p in pos.items():
            if name != a or (b, g) not in pos:
                continue
            q = pos[b, g]
            h, v = float(recorded.haversine(p[0], p[1], q[0], q[1])), abs(p[2] - q[2])
            sev = max((h + recorded.TOL_M) / MIN_H, (v + recorded.TOL_M) / MIN_V)   # rounding is no loss
            if best is None or sev < best[0] or (sev == best[0] and g * dt < best[1]):
                best = (sev, g * dt, h, v)
            if sev < 1:
                loss.append(g * dt)
        if best is not None and best[0] < k:
            out[a, b] = (bool(loss), min(loss, default=np.nan), max(loss, default=np.nan), *best[1:])
    return out


def test_truth_equals_a_plain_loop_on_crossing_parallel_and_gapped_flights():
    df = _flights()
    tr = recorded.truth(df, MIN_H, MIN_V)
    brute = _brute(df)
    assert set(zip(tr.a, tr.b)) == set(brute)
    for r in tr.itertuples():
        los, start, end, t_cpa, h, v = brute[r.a, r.b]
        assert r.los == los and r.t_cpa == t_cpa
        np.testing.assert_allclose([r.los_start, r.los_end, r.h_cpa_m, r.v_cpa_m], [start, end, h, v], atol=1e-6)
    by = tr.set_index(["a", "b"])
    cross = by.loc[("cross_e", "cross_n")]
    assert cross.los and cross.los_start < 603 < cross.los_end and cross.v_cpa_m == pytest.approx(100)
    par = by.loc[("par_a", "par_b")]
    assert not par.los and par.h_cpa_m == pytest.approx(1.5 * MIN_H, rel=0.01)
    assert not by.loc[("gap_e", "gap_n")].los          # they met while gap_e was silent: no truth there
    assert ("gap_n", "level") not in by.index or not by.loc[("gap_n", "level")].los   # 1,000 ft apart: separated
    assert list(tr.columns[:11]) == ["a", "b", "a_hex", "b_hex", "planned", "los", "los_start", "los_end", "t_cpa",
                                     "h_cpa_m", "v_cpa_m"]
    assert (tr.a_hex == tr.a.map(sbs.hex_idents(df.traj_id.unique()))).all()


def test_resample_stays_within_reports_and_never_crosses_a_long_silence():
    df = _flight("g", 2.0, 30, 0, 0, 200, 0, 10_000, silent=range(10, 14))   # reports 2-92 s, 142-292 s
    grid = recorded.resample(df, 5.0, 30.0)
    t = grid.k.to_numpy() * 5.0
    assert t.min() >= 2.0 and t.max() <= 292.0
    assert not ((t > 92.0) & (t < 142.0)).any()
    assert len(grid) == len(np.unique(grid.k))


def _collection() -> Path:
    spec = importlib.util.find_spec("traffic")
    assert spec is not None, "the traffic package (a dependency) is not installed"
    return Path(spec.origin).parent / "data" / "samples" / "collections" / "switzerland.json.gz"


def test_reader_gives_finite_time_sorted_rows_in_metres():
    raw = pd.read_json(_collection(), dtype={"icao24": str, "callsign": str})
    df = recorded.read(raw, flights=5)
    assert df.traj_id.nunique() == 5 and df.traj_id.equals(df.flight_id)
    assert np.isfinite(df[["t", "lat", "lon", "alt"]].to_numpy()).all()
    assert (np.diff(df.t.to_numpy()) >= 0).all()
    assert df.alt.between(9_000, 15_000).all()         # FL300 and above, in metres
    assert df.speed_ms.median() > 150
    one = df[df.traj_id == df.traj_id.iloc[0]]
    assert one.icao24.nunique() == 1 and (np.diff(one.t) > 0).all()


def test_reader_refuses_a_collection_without_positions():
    with pytest.raises(ValueError, match="latitude"):
        recorded.read(pd.DataFrame({"timestamp": [], "icao24": [], "callsign": []}))


def test_record_takes_more_of_follows_settings(tmp_path):
    """Two airliners 3 km abeam at the same level: nothing at the UAV minima, an alert at 5 NM; the alert
    carries the pair's predicted separation."""
    df = pd.concat([_flight("a", 0, 40, 0, 0, 230, 0, 11_000), _flight("b", 0, 40, 0, 3_000, 230, 0, 11_000)])
    feed = tmp_path / "feed.sbs"
    sbs.write_sbs(df, feed)
    kw = dict(probe="radius", level=0.0)
    _, plain, _ = operating.record(feed, **kw)
    _, manned, summary = operating.record(feed, min_h_m=MIN_H, min_v_m=MIN_V, lookahead_s=(30.0, 60.0), **kw)
    assert plain == []
    assert [r["state"] for r in manned][0] == "new" and manned[-1]["state"] == "closed"
    assert all(abs(r["predicted_horizontal_m"] - 3000) < 300 for r in manned if r["state"] != "closed")
    assert summary["skipped"].get("spike", 0) <= 2


def test_a_table_with_ground_speed_is_written_with_velocity_messages():
    df = _flight("v", 0, 3, 0, 0, 230, 0, 11_000)
    plain = list(sbs.parse(sbs.to_sbs(df)))
    fast = list(sbs.parse(sbs.to_sbs(df.assign(speed_ms=230.0, track_deg=90.0, vrate_ms=[0.0, 5.0, np.nan]))))
    assert not any(isinstance(r, sbs.Velocity) for r in plain)
    vel = [r for r in fast if isinstance(r, sbs.Velocity)]
    assert [round(v.speed, 1) for v in vel] == [230.0] * 3 and vel[0].track == 90.0
    assert vel[1].vrate == pytest.approx(5.0, abs=0.01) and np.isnan(vel[2].vrate)
    assert [r for r in fast if not isinstance(r, sbs.Velocity)] == plain
