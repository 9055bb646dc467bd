"""A hovering UAV is a track: a report repeating the last position at a later time is evidence that the UAV
is still there. Only a repeated *time* is a duplicate; a repeat is distrusted (``frozen_position``) when the
aircraft says it is moving (``MSG,4``) or when it lasts longer than any hover. The same rule offline."""
import json
from datetime import datetime

import numpy as np
import pandas as pd
import pytest

from rlstm_utils.cli import main
from rlstm_utils.data.cleaning import CleaningConfig, clean
from rlstm_utils.feeds import sbs
from rlstm_utils.surveillance.service import Service, ServiceConfig
from rlstm_utils.surveillance.tracks import Tracks

T0 = sbs.DEFAULT_BASE.timestamp()
LAT0, LON0, ALT_FT = 36.0, 120.0, 400          # 122 m up, quantised to 25 ft as receivers send it
M_LAT = 110_959.0                               # metres per degree of latitude at 36 N


def _line(ident, t, lat, lon, alt_ft=ALT_FT):
    day, clock = sbs._stamp(T0 + t)
    return f"MSG,3,1,1,{ident},1,{day},{clock},{day},{clock},,{alt_ft:.0f},,,{lat:.5f},{lon:.5f},,,0,0,0,0"


def _speed(ident, t, knots):
    day, clock = sbs._stamp(T0 + t)
    return f"MSG,4,1,1,{ident},1,{day},{clock},{day},{clock},,,{knots:.0f},90.0,,,0,,0,0,0,0"


def _hover(ident, north_m, seconds, every=1.0, start=0.0):
    """A UAV holding one position, as a receiver sends it (5 decimals, 25 ft steps): the same line each time."""
    return [(start + t, _line(ident, start + t, LAT0 + north_m / M_LAT, LON0))
            for t in np.arange(0.0, seconds, every)]


def _follow(tmp_path, lines, *options):
    feed, alerts = tmp_path / "feed.sbs", tmp_path / "alerts.jsonl"
    feed.write_text("\n".join(text for _, text in sorted(lines, key=lambda x: x[0])) + "\n")
    assert main(["follow", "--replay", str(feed), "--alerts", str(alerts), "--origin=36.0,120.0",
                 "--status-every", "0", *options]) == 0
    records = [json.loads(x) for x in alerts.read_text().splitlines()] if alerts.exists() else []
    return [dict(r, t=datetime.fromisoformat(r["t"].replace("Z", "+00:00")).timestamp() - T0) for r in records]


def test_a_repeated_position_refreshes_the_track():
    tracks = Tracks()
    for t in range(5):
        slot = tracks.add(sbs.Position(t=float(t), hex="AAAAAA", lat=LAT0, lon=LON0, alt=100.0))
        assert slot is not None
    assert tracks.count[slot] == 5 and tracks.t_last[slot] == 4.0 and not tracks.skipped
    assert tracks.add(sbs.Position(t=4.0, hex="AAAAAA", lat=LAT0, lon=LON0, alt=100.0)) is None
    assert tracks.skipped == {"duplicate_time": 1}           # only a repeated time is a duplicate


def test_two_uavs_hovering_30_m_apart_alert_within_one_probe_cycle_of_confirmation(tmp_path):
    """At follow's defaults. The second UAV's third report confirms it (t = 12 s); the batch of that
    report is probed at once (a second's batch, probed every batch)."""
    lines = _hover("AAAAAA", 0.0, 300) + _hover("BBBBBB", 30.0, 290, start=10.0)
    records = _follow(tmp_path, lines)
    opened = [r for r in records if r["state"] == "new"]
    assert len(opened) == 1, records                         # one alert, held open for the whole hover
    assert opened[0]["t"] - 12.0 <= 2.0
    assert [r["reason"] for r in records if r["state"] == "closed"] == ["end_of_input"]


def test_a_uav_flying_through_a_hovering_one_alerts_15_s_before_the_loss(tmp_path):
    """A UAV at 10 m/s heading north, straight at one hovering 600 m ahead at its level: separation is lost
    (50 m) at t = 55 s; the alert must be up by t = 40 s."""
    lines = _hover("AAAAAA", 600.0, 120)
    lines += [(t, _line("BBBBBB", t, LAT0 + 10.0 * t / M_LAT, LON0)) for t in np.arange(0.0, 120.0, 1.0)]
    opened = [r for r in _follow(tmp_path, lines) if r["state"] == "new"]
    assert opened and opened[0]["t"] <= 55.0 - 15.0, opened


def test_quantised_positions_hold_one_loss_of_separation_open(tmp_path):
    """Two UAVs hovering 20 m apart with GNSS noise, positions rounded to 5 m: one continuous loss of
    separation is one alert, not an alert opening and closing as the rounding flips."""
    rng = np.random.default_rng(4)
    lines = []
    for ident, north in (("AAAAAA", 0.0), ("BBBBBB", 20.0)):
        for t in np.arange(0.0, 200.0, 1.0):
            n = np.round((north + rng.normal(0, 1.5)) / 5.0) * 5.0
            e = np.round(rng.normal(0, 1.5) / 5.0) * 5.0
            lines.append((t, _line(ident, t, LAT0 + n / M_LAT, LON0 + e / 90_164.0)))
    records = _follow(tmp_path, lines)
    assert sum(r["state"] == "new" for r in records) == 1, [(r["t"], r["state"]) for r in records]


def test_a_repeated_position_from_an_aircraft_reporting_speed_is_frozen_not_trusted():
    service = Service(ServiceConfig(status_every_s=0))
    for t in np.arange(0.0, 20.0, 1.0):
        service.step(_line("CCCCCC", t, LAT0, LON0))
        service.step(_speed("CCCCCC", t + 0.5, 40))            # 40 kt: moving, but its position does not
    service.finish()
    slot = service.tracks.slot_of.get("CCCCCC")
    assert service.skipped["frozen_position"] >= 15
    assert slot is None or service.tracks.frozen[slot]
    assert service.tracks.events["frozen"] >= 1


def test_a_position_held_sooner_than_the_aircraft_could_stop_is_frozen_a_uav_stopping_is_a_hover():
    """Without MSG,4: an aircraft at 120 m/s reporting every 5 s repeats a position (it cannot have stopped
    in 5 s at 1 g); a UAV at 10 m/s stops and hovers (it can, in the 1 s between its reports)."""
    tracks = Tracks()
    lat = [LAT0 + 600.0 * k / M_LAT for k in range(6)] + [LAT0 + 3000.0 / M_LAT] * 2
    for k, la in enumerate(lat):
        tracks.add(sbs.Position(t=5.0 * k, hex="EEEEEE", lat=la, lon=LON0, alt=900.0))
    assert tracks.skipped["frozen_position"] == 2 and tracks.frozen[tracks.slot_of["EEEEEE"]]   # 5 and 10 s
    for k in range(20):
        north = 10.0 * min(k, 10)                                 # 10 m/s for 10 s, then holding
        tracks.add(sbs.Position(t=float(k), hex="FFFFFF", lat=LAT0 + (north + 500) / M_LAT, lon=LON0, alt=50.0))
    slot = tracks.slot_of["FFFFFF"]
    assert tracks.count[slot] == 20 and not tracks.frozen[slot]


def test_a_repeat_longer_than_any_hover_is_frozen():
    cfg = CleaningConfig()
    tracks = Tracks()
    n = int(cfg.max_hover_s) + 30
    for t in range(n):
        tracks.add(sbs.Position(t=float(t), hex="DDDDDD", lat=LAT0, lon=LON0, alt=100.0))
    slot = tracks.slot_of["DDDDDD"]
    assert tracks.frozen[slot] and tracks.skipped["frozen_position"] >= 29
    tracks.add(sbs.Position(t=float(n), hex="DDDDDD", lat=LAT0 + 1e-4, lon=LON0, alt=100.0))
    assert not tracks.frozen[slot]                           # it moved: trusted again


def _table(gs=None, n=40):
    df = pd.DataFrame(dict(traj_id="h", flight_id="h", t=np.arange(n, dtype=float), lat=LAT0, lon=LON0,
                           alt=100.0))
    df.loc[:9, "lat"] = LAT0 + np.arange(10) * 1e-4 - 1e-3              # arrives, then hovers
    if gs is not None:
        df["gs"] = gs
    return df


@pytest.mark.parametrize("gs, kept", [(None, 40), (0.0, 40), (20.0, 11)])       # it arrives at 11 m/s
def test_offline_cleaning_keeps_a_hover_and_drops_a_frozen_position(gs, kept):
    out, clog = clean(_table(gs), CleaningConfig(min_points=5))
    assert len(out) == kept
    rules = set(clog.table.rule)
    assert ("frozen_position" in rules) == (kept < 40) and "stale_position" not in rules
