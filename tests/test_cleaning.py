import numpy as np
import pandas as pd
import pytest
from conftest import make_traj

from rlstm_utils.data import cleaning, sources

CFG = cleaning.CleaningConfig(min_points=5)


def rules(clog):
    return clog.table.groupby("rule").rows.sum().to_dict()


def test_clean_data_passes_untouched():
    df = make_traj(30)
    out, clog = cleaning.clean(df, CFG)
    assert len(out) == 30 and clog.table.empty
    assert clog.summary.points.tolist() == [30] * len(clog.summary)


def test_input_is_never_modified():
    df = make_traj(30)
    df.loc[3, "lat"] = np.nan
    copy = df.copy()
    cleaning.clean(df, CFG)
    pd.testing.assert_frame_equal(df, copy)


def test_missing_and_out_of_range_are_logged_drops():
    df = make_traj(30)
    df.loc[3, "lat"] = np.nan
    df.loc[5, "lat"] = 95.0
    out, clog = cleaning.clean(df, CFG)
    assert rules(clog) == {"missing": 1, "out_of_range": 1}
    assert len(out) == 28


def test_duplicate_and_backwards_times():
    df = make_traj(30)
    df.loc[4, "t"] = df.loc[3, "t"]            # duplicate
    df.loc[10, "t"] = df.loc[2, "t"] + 0.5     # arrives late: backwards
    out, clog = cleaning.clean(df, CFG)
    assert rules(clog) == {"duplicate_time": 1, "backwards_time": 1}
    assert out.t.is_monotonic_increasing


def test_a_repeated_position_is_a_hover_unless_the_aircraft_reports_moving():
    df = make_traj(30)
    df.loc[6, ["lat", "lon", "alt"]] = df.loc[5, ["lat", "lon", "alt"]].to_numpy()
    out, clog = cleaning.clean(df, CFG)
    assert rules(clog) == {} and len(out) == 30
    _, clog = cleaning.clean(df.assign(gs=12.0), CFG)
    assert rules(clog) == {"frozen_position": 1}


def test_spikes_are_dropped_and_the_track_continues():
    df = make_traj(30)
    df.loc[10, "lat"] += 0.05                  # 5.5 km jump in 2 s
    df.loc[20, "alt"] += 500                   # 250 m/s climb
    out, clog = cleaning.clean(df, CFG)
    assert rules(clog) == {"spike": 2}
    assert len(out) == 28


def test_the_log_holds_each_dropped_report_where_and_when_it_was():
    df = make_traj(30)
    df.loc[10, "lat"] += 0.05                  # a spike
    df.loc[6, ["lat", "lon", "alt"]] = df.loc[5, ["lat", "lon", "alt"]].to_numpy()   # frozen: it reports moving
    df = pd.concat([df, make_traj(40, "b")], ignore_index=True).assign(gs=12.0)
    _, clog = cleaning.clean(df, cleaning.CleaningConfig(min_points=5, max_points=20))
    log = clog.table
    assert list(log.columns) == ["rule", "traj_id", "rows", "detail", "t", "lat", "lon", "alt"]
    drops = log[log.rule.isin(["frozen_position", "spike"])].set_index("rule")
    for rule, row in ((r, df.loc[k]) for r, k in (("frozen_position", 6), ("spike", 10))):
        assert drops.loc[rule, ["t", "lat", "lon", "alt"]].tolist() == row[["t", "lat", "lon", "alt"]].tolist()
    assert (drops.rows == 1).all()
    split = log[log.rule == "segment"]                    # a split drops nothing: one row, no position
    assert split.rows.tolist() == [28, 40] and split[["t", "lat"]].isna().all().all()


@pytest.mark.parametrize("value", [np.inf, -np.inf])
@pytest.mark.parametrize("column", ["t", "lat", "lon", "alt"])
def test_non_finite_values_are_logged_drops(column, value):
    df = make_traj(30)
    df.loc[7, column] = value
    out, clog = cleaning.clean(df, CFG)
    assert rules(clog) == {"non_finite": 1}
    assert len(out) == 29 and np.isfinite(out[["t", "lat", "lon", "alt"]].to_numpy()).all()


def test_absurd_altitude_is_out_of_range():
    df = make_traj(30)
    df.loc[7, "alt"] = 1e300                   # finite, but overflows East-North-Up
    _, clog = cleaning.clean(df, CFG)
    assert rules(clog) == {"out_of_range": 1}


def _spoofed(n=80, start=30, length=30, north_m=500_000.0, dt=2.0):
    df = make_traj(n, dt=dt)
    df.loc[start:start + length - 1, "lat"] += north_m / 111_000.0
    return df


def test_long_spoof_that_returns_is_dropped():
    """30 reports (60 s, longer than max_gap_s) 500 km away: the old spike rule adopted them."""
    out, clog = cleaning.clean(_spoofed(), CFG)
    assert rules(clog) == {"spoof": 30, "gap": 1}          # the hole is split, never bridged
    assert out.traj_id.nunique() == 2 and len(out) == 50
    assert out.lat.max() < 37


def test_spoof_that_never_returns_is_dropped():
    out, clog = cleaning.clean(_spoofed(start=50, length=30), CFG)
    assert rules(clog) == {"spoof": 30} and len(out) == 50 and out.lat.max() < 37


def test_spoof_at_the_first_point_drops_that_point():
    df = make_traj(30)
    df.loc[0, "lat"] += 1.0
    out, clog = cleaning.clean(df, CFG)
    assert rules(clog) == {"spike": 1}
    assert out.t.tolist() == df.t.iloc[1:].tolist()


def test_spoofed_run_at_the_start_is_dropped():
    out, clog = cleaning.clean(_spoofed(start=0, length=10), CFG)
    assert rules(clog) == {"spoof": 10} and len(out) == 70


def test_restart_after_a_gap_does_not_adopt_a_far_spoof():
    """Silence, then 25 reports 500 km away, then the real track again."""
    df = _spoofed(n=120, start=40, length=25)
    df.loc[40:, "t"] += 30                      # a real 30 s silence before the spoof
    out, clog = cleaning.clean(df, CFG)
    assert rules(clog)["spoof"] == 25 and out.lat.max() < 37


def test_far_restart_after_a_gap_is_kept_when_large():
    """Two genuine pieces that no aircraft could join: kept apart, not called a spoof."""
    a, b = make_traj(40), make_traj(40, lat0=40.0)
    b["t"] += a.t.max() + 60
    out, clog = cleaning.clean(pd.concat([a, b], ignore_index=True), CFG)
    assert rules(clog) == {"gap": 1} and out.traj_id.nunique() == 2 and len(out) == 80


def test_jittered_time_drops_one_report_not_the_track():
    df = make_traj(30)
    df.loc[10, "t"] = df.loc[9, "t"] + 0.01     # 20 m in 0.01 s: one impossible report (exact times)
    out, clog = cleaning.clean(df, CFG)
    assert rules(clog) == {"spike": 1} and len(out) == 29


def test_a_receiver_feed_is_allowed_its_quantisation_and_jitter():
    assert not cleaning.within_reach(20.0, 0.0, 0.01, 150.0, 40.0)                 # exact times: a spike
    assert cleaning.within_reach(20.0, 0.0, 0.01, 150.0, 40.0, quantised=True)     # SBS receive times jitter
    assert not cleaning.within_reach(400.0, 0.0, 2.0, 150.0, 40.0, quantised=True)


def test_gaps_split_never_bridge():
    df = make_traj(40)
    df.loc[20:, "t"] += 60
    out, clog = cleaning.clean(df, CFG)
    assert out.traj_id.nunique() == 2
    assert (out.groupby("traj_id").t.diff().dropna() <= CFG.max_gap_s).all()
    assert rules(clog) == {"gap": 1}


def test_thin_keeps_every_nth_report():
    df = make_traj(40, dt=1.0)
    out, clog = cleaning.clean(df, cleaning.CleaningConfig(thin_every=2, min_points=5))
    assert out.t.tolist() == df.t.iloc[::2].tolist()     # original reports, no interpolation
    assert rules(clog) == {"thin": 20}


def test_segment_and_too_short():
    df = pd.concat([make_traj(250, "long"), make_traj(10, "short")])
    out, clog = cleaning.clean(df, cleaning.CleaningConfig(min_points=21, max_points=120))
    sizes = out.groupby("traj_id").size()
    assert len(sizes) == 3 and sizes.max() <= 120 and sizes.min() >= 80
    assert rules(clog) == {"segment": 250, "too_short": 10}


def test_single_point_is_dropped_with_a_log():
    out, clog = cleaning.clean(make_traj(1), CFG)
    assert out.empty and rules(clog) == {"too_short": 1}


JET = cleaning.CleaningConfig(min_points=5, max_speed_ms=350.0)   # these samples are airliners


def _max_speed(out):
    from rlstm_utils.data import geo

    return max(np.nanmax(geo.ground_speed(g.lat, g.lon, g.t)) for _, g in out.groupby("traj_id"))


@pytest.mark.parametrize("name", ["noisy_spoofing", "noisy_time_issue"])
def test_noisy_traffic_samples(name):
    """traffic's noisy_* samples: real ADS-B with spoofed and time-inconsistent positions."""
    from traffic.data import samples

    df = sources.from_traffic(getattr(samples, name).data.assign(flight_id=name))
    raw_speed = _max_speed(df.assign(traj_id="x"))
    out, clog = cleaning.clean(df, JET)
    assert raw_speed > 1000                        # the raw data hold impossible jumps...
    dropped = rules(clog)
    assert dropped.get("spike", 0) + dropped.get("spoof", 0) > 100   # ...the tracker drops them, logged...
    # ...and none is left: no step past the per-track limit's ceiling (1 %: local-frame approximation); steps of
    # 350-430 m/s on the track stay -- positions stamped to the whole second, one late and the next on time
    assert _max_speed(out) <= cleaning.SPEED_MARGIN * cleaning.FASTEST_MS * 1.01
    assert out.groupby("traj_id").t.diff().dropna().gt(0).all()
    assert clog.summary.points.iloc[-1] == len(out)
