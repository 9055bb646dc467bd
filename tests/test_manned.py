"""Manned aircraft are tracked, not dropped as spikes: per-track speed limits (own speed, reported
velocity) and a reach test that allows the feed's quantisation and receive-time jitter."""
from datetime import datetime

import numpy as np
import pytest

from rlstm_utils.feeds import sbs
from rlstm_utils.surveillance.service import Service, ServiceConfig

T0 = sbs.DEFAULT_BASE.timestamp()


def _stamp(t):
    return sbs._stamp(T0 + t)


def _airliner(n=300, interval=0.4, speed=230.0, climb=10.0, jitter=0.1, velocity=True, seed=0):
    """SBS lines of a climbing airliner as a receiver writes them: positions to 5 decimals, altitude in
    whole 25 ft steps, receive times jittered; MSG,4 velocity after every position if ``velocity``."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * interval
    seen = t + rng.uniform(-jitter, jitter, n)
    lat = 48.0 + speed * t / 111_200.0
    alt_ft = np.round((3000 + climb * t) / 0.3048 / 25) * 25
    lines = []
    for k in range(n):
        day, clock = _stamp(seen[k])
        lines.append(f"MSG,3,1,1,3C6DD1,1,{day},{clock},{day},{clock},,{alt_ft[k]:.0f},,,{lat[k]:.5f},"
                     f"2.35000,,,0,0,0,0")
        if velocity:
            lines.append(f"MSG,4,1,1,3C6DD1,1,{day},{clock},{day},{clock},,,{speed / 0.514444:.0f},0.0,,,"
                         f"{climb / 0.00508:.0f},,0,0,0,0")
    return lines


def _run(lines):
    service = Service(ServiceConfig(status_every_s=0))
    for line in lines:
        service.step(line)
    service.finish()
    return service


def test_the_parser_reads_velocity_messages():
    day, clock = _stamp(1.0)
    v = sbs.Parser().line(f"MSG,4,1,1,3C6DD1,1,{day},{clock},{day},{clock},,,447,90.0,,,1984,,0,0,0,0")
    assert isinstance(v, sbs.Velocity) and v.speed == pytest.approx(447 * 0.514444, rel=1e-4)
    assert v.track == 90.0 and v.vrate == pytest.approx(1984 * 0.00508, rel=1e-3)
    assert datetime.fromtimestamp(v.t).year == 2026


@pytest.mark.parametrize("velocity, most_dropped", [(True, 0), (False, 3)])
def test_a_climbing_airliner_is_tracked_not_dropped_as_spikes(velocity, most_dropped):
    s = _run(_airliner(velocity=velocity))
    assert s.skipped.get("spike", 0) <= most_dropped
    assert s.stats["reports"] >= 300 - most_dropped


def test_a_uav_gps_jump_is_still_a_spike():
    lines = []
    for k in range(40):
        day, clock = _stamp(2.0 * k)
        lat = 36.0 + 10.0 * 2 * k / 111_000 + (2000 / 111_000 if k == 20 else 0.0)    # 2 km off once
        lines.append(f"MSG,3,1,1,ABC123,1,{day},{clock},{day},{clock},,300,,,{lat:.6f},120.000000,,,0,0,0,0")
    s = _run(lines)
    assert s.skipped.get("spike", 0) == 1 and s.stats["reports"] == 39


def test_an_airliner_reporting_every_10_s_is_tracked_without_velocity():
    """Its second report is a spike at the UAV limit (2.3 km in 10 s); the third comes 20 s after the last kept
    one, past the 10 s gap: the track restarts at the speed the refused report showed, not at none (which
    refused every other report for ever)."""
    s = _run(_airliner(n=60, interval=10.0, climb=0.0, jitter=0.0, velocity=False))
    assert s.skipped.get("spike", 0) == 1
    assert s.stats["reports"] == 59
    assert s.tracks.events["gap"] == 1


@pytest.mark.parametrize("with_gs", [True, False])
def test_offline_cleaning_uses_the_same_per_track_limit(with_gs):
    """A table of the airliner (230 m/s, exact positions): cleaning keeps every report, as ``follow`` does; by
    the fixed UAV limit (150 m/s) every report after the first was unreachable. Without a reported speed the
    track's own speed raises its limit once it has one: the first step (460 m in 2 s) is past 150 m/s, so the
    table starts slower and accelerates."""
    import pandas as pd

    from rlstm_utils.data import cleaning
    t = np.arange(60) * 2.0
    speed = np.minimum(100.0 + 5.0 * t, 230.0)                   # 100 m/s, accelerating to 230 m/s
    lat = 48.0 + np.concatenate([[0.0], np.cumsum(speed[1:] * 2.0)]) / 111_200.0
    df = pd.DataFrame(dict(traj_id="a", flight_id="a", t=t, lat=lat, lon=2.35, alt=3000.0))
    if with_gs:
        df["gs"] = speed
    out, clog = cleaning.clean(df, cleaning.CleaningConfig(min_points=5))
    assert len(out) == 60, clog.table.groupby("rule").rows.sum().to_dict()
