"""SBS as a real receiver writes it. ``data/dump1090_paris.sbs``: 20 s of Debian's dump1090-mutability
(1.15~20180310) SBS output, its ``MSG,1``, ``3`` and ``4`` lines, while an airliner (393322) climbed through
15,400 ft at 352 kt; its recorded Mode S frames were played to the receiver's Beast input at real time
(``benchmarks/receiver_replay.py --start-min 24 --tz Europe/Paris``). dump1090-mutability stamps each line
with its receive time in its *local* time zone, here Paris (UTC+1 in December)."""
import calendar
from pathlib import Path

import pytest

from rlstm_utils import cli
from rlstm_utils.cli import follow
from rlstm_utils.feeds import feed, sbs
from rlstm_utils.surveillance.service import Service, ServiceConfig

FIXTURE = Path(__file__).parent / "data" / "dump1090_paris.sbs"
LINES = FIXTURE.read_bytes().splitlines()
RECEIVED = calendar.timegm((2026, 12, 18, 17, 27, 47)) + 0.841    # the first line's receive time, UTC
POSITIONS = sum(1 for line in LINES if line.startswith(b"MSG,3") and line.split(b",")[14])


def _live(zone):
    """The fixture through a live service whose wall clock reads 10 s after the first line was received."""
    service = Service(ServiceConfig(status_every_s=0, live=True, sbs_zone=zone))
    service.clock.wall = lambda: RECEIVED + 10.0
    for line in LINES:
        service.step(line)
    service.finish()
    return service


def test_the_fixture_is_an_airliner_as_dump1090_writes_it():
    assert POSITIONS == 40 and len(LINES) == 84 and FIXTURE.read_bytes().count(b"\r\n") == 84
    assert b"MSG,3,1,1,393322,1,2026/12/18,18:27:47.841," in LINES[0]


def test_a_receiver_stamping_local_time_is_followed_with_its_zone_and_lost_without():
    lost = _live(None)                # read as UTC, every report is an hour ahead of the wall clock
    assert lost.stats["reports"] == 0 and lost.skipped["future_time"] == POSITIONS and len(lost.tracks) == 0
    kept = _live("Europe/Paris")
    assert kept.skipped["future_time"] == 0 and kept.skipped["spike"] == 0
    assert kept.stats["reports"] == POSITIONS - kept.skipped["duplicate_time"] - kept.skipped["frozen_position"]
    assert kept.stats["reports"] >= 38 and dict(kept.tracks.events) == {"new": 1}
    last = kept.tracks.last([kept.tracks.slot_of["393322"]])[0]
    assert kept.now == last[0] == pytest.approx(RECEIVED + 21.156, abs=1e-3)   # the last fix, 18:28:08.997 Paris
    assert last[3] == pytest.approx(15600 * sbs.FEET)


def test_a_replayed_recording_reads_the_same_zone():
    recs = [r for r in feed.replay(FIXTURE, zone="Europe/Paris") if isinstance(r, sbs.Position)]
    assert len(recs) == POSITIONS and recs[0].t == pytest.approx(RECEIVED + 0.910, abs=1e-3)
    utc = [r for r in feed.replay(FIXTURE) if isinstance(r, sbs.Position)]
    assert utc[0].t - recs[0].t == pytest.approx(3600.0)


@pytest.mark.parametrize("date, clock, zone, utc", [
    ("2026/12/19", "00:30:00.000", "Europe/Paris", (2026, 12, 18, 23, 30)),   # local midnight is UTC yesterday
    ("2026/07/01", "12:00:00.000", "Europe/Paris", (2026, 7, 1, 10, 0)),      # summer time: UTC+2
    ("2026/03/29", "03:30:00.000", "Europe/Paris", (2026, 3, 29, 1, 30)),     # just after the spring change
    ("2026/12/18", "07:15:00.000", "America/New_York", (2026, 12, 18, 12, 15)),
    ("2026/12/18", "12:00:00.000", "Asia/Kathmandu", (2026, 12, 18, 6, 15)),  # UTC+5:45
])
def test_local_stamps_are_read_as_utc(date, clock, zone, utc):
    line = f"MSG,3,1,1,393322,1,{date},{clock},{date},{clock},,15400,,,48.69,2.15,,,,,,0"
    p = sbs.Parser(zone=zone).line(line)
    assert p.t == calendar.timegm((*utc, 0))
    assert sbs.Parser().line(line).t == calendar.timegm((*(int(v) for v in date.split("/")), 0, 0, 0)) \
        + sum(float(v) * k for v, k in zip(clock.split(":"), (3600, 60, 1)))


def test_follow_takes_the_receivers_zone():
    args = cli.parser().parse_args(["follow", "--sbs", "127.0.0.1:30003", "--sbs-tz", "Europe/Paris"])
    assert follow.config_from_args(args)[0].service.sbs_zone == "Europe/Paris"
    args = cli.parser().parse_args(["follow", "--sbs", "127.0.0.1:30003"])
    assert follow.config_from_args(args)[0].service.sbs_zone is None                    # UTC
    with pytest.raises(SystemExit) as exc:
        cli.parser().parse_args(["follow", "--sbs", "127.0.0.1:30003", "--sbs-tz", "Paris/Nowhere"])
    assert exc.value.code == 2


def test_a_feed_an_hour_ahead_names_the_option_once(caplog):
    with caplog.at_level("WARNING"):
        _live(None)
    said = [r.getMessage() for r in caplog.records if "--sbs-tz" in r.getMessage()]
    assert len(said) == 1 and "1.0 h ahead" in said[0]
