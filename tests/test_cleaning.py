import numpy as np
import pandas as pd
import pytest
from conftest import make_traj

from rlstm_utils import cleaning, sources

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


def test_stale_positions():
    df = make_traj(30)
    df.loc[6, ["lat", "lon", "alt"]] = df.loc[5, ["lat", "lon", "alt"]].to_numpy()
    _, clog = cleaning.clean(df, CFG)
    assert rules(clog) == {"stale_position": 1}


def test_spikes_are_dropped_and_the_track_continues():
    df = make_traj(30)
    df.loc[10, "lat"] += 0.05                  # 5.5 km jump in 2 s
    df.loc[20, "alt"] += 500                   # 250 m/s climb
    out, clog = cleaning.clean(df, CFG)
    assert rules(clog) == {"spike": 2}
    assert len(out) == 28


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
    from rlstm_utils import geo

    return max(np.nanmax(geo.ground_speed(g.lat, g.lon, g.t)) for _, g in out.groupby("traj_id"))


@pytest.mark.parametrize("name", ["noisy_spoofing", "noisy_time_issue"])
def test_noisy_traffic_samples(name):
    """traffic's noisy_* samples: real ADS-B with spoofed and time-inconsistent positions."""
    import traffic.data.samples as samples

    df = sources.from_traffic(getattr(samples, name).data.assign(flight_id=name))
    raw_speed = _max_speed(df.assign(traj_id="x"))
    out, clog = cleaning.clean(df, JET)
    assert raw_speed > 1000                        # the raw data hold impossible jumps...
    assert rules(clog)["spike"] > 100              # ...the spike rule drops them, logged...
    assert _max_speed(out) <= JET.max_speed_ms * 1.01   # ...and none is left (1 %: local-frame approximation)
    assert out.groupby("traj_id").t.diff().dropna().gt(0).all()
    assert clog.summary.points.iloc[-1] == len(out)
