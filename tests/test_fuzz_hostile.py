"""Hostile inputs and surroundings of ``follow``: impossible dates, a replay slowed past ``--duration``, a
status nobody can write, an alerts file removed while written, a feed resent from its start, and lines
no receiver writes (NUL bytes, 10 MB, other message types, the same line twice)."""
import json
import shutil
from collections import Counter

import pytest

from rlstm_utils.cli import main
from rlstm_utils.core.errors import OutputError
from rlstm_utils.encounters import scenario
from rlstm_utils.feeds import feed, sbs
from rlstm_utils.surveillance.conflicts import SCHEMA
from rlstm_utils.surveillance.service import Service, ServiceConfig
from rlstm_utils.surveillance.sink import AlertFile

QUICK = ["follow", "--probe", "radius", "--level", "0", "--status-every", "0"]
LINE = "MSG,3,1,1,4AC8B3,1,{date},10:00:00.000,{date},10:00:00.000,,300,,,36.1,120.1,,,,,,"


@pytest.fixture(scope="module")
def enc(tmp_path_factory):
    df, _ = scenario.encounters(seed=7, n_pairs=4, n_distractors=4)
    path = tmp_path_factory.mktemp("hostile") / "enc.sbs"
    lines = list(sbs.to_sbs(df))
    path.write_text("\n".join(lines) + "\n")
    return {"lines": lines, "path": path}


def _alerts(lines):
    service = Service(ServiceConfig())
    alerts = [a for line in lines for a in service.step(line if isinstance(line, bytes) else line.encode())]
    return service, alerts + service.finish()


def test_a_day_that_does_not_exist_is_a_bad_time_not_another_day():
    counts = Counter()
    got = list(sbs.parse([LINE.format(date=d) for d in ("2026/02/31", "2026/04/31", "2028/02/29")], counts))
    assert counts == {"bad_time": 2} and len(got) == 1          # 2028 is a leap year


def test_a_paced_replay_ends_at_its_duration_even_in_a_long_wait():
    class Rec(tuple):
        t = property(lambda self: self[0])

    now = [0.0]
    out = list(feed.paced([Rec((0.0,)), Rec((50.0,)), Rec((51.0,))], speed=0.001, deadline=2.0,
                          sleep=lambda s: now.__setitem__(0, now[0] + s), clock=lambda: now[0]))
    assert len(out) == 1 and now[0] == pytest.approx(2.0)       # it would have waited 50,000 s


def test_a_status_that_cannot_be_written_is_refused_at_start(enc, tmp_path, capsys):
    alerts = tmp_path / "a.jsonl"
    rc = main([*QUICK, "--replay", str(enc["path"]), "--status", "/proc/follow-status.json",
               "--alerts", str(alerts)])
    assert rc == OutputError.exit_code and not alerts.exists()          # before the alerts file was opened
    assert "--status /proc/follow-status.json: cannot be written" in capsys.readouterr().err


def test_an_alerts_file_removed_while_written_is_made_again(enc, tmp_path, caplog):
    folder = tmp_path / "out"
    service = Service(ServiceConfig())
    service.alerts.out = sink = AlertFile(folder / "a.jsonl")
    for k, line in enumerate(enc["lines"]):
        if k == 300:
            shutil.rmtree(folder)                                 # the folder and the file with it
        service.step(line.encode())
    service.finish()
    sink.close()
    written = (folder / "a.jsonl").read_text().splitlines()
    assert written and all(json.loads(line)["schema"] == SCHEMA for line in written)
    assert "was removed while this run wrote it" in caplog.text


def test_a_feed_resent_from_its_start_does_not_hold_back_the_open_batch(enc):
    service = Service(ServiceConfig())
    for line in enc["lines"][:200]:
        service.step(line.encode())
    assert service.batch_wall is not None
    service.batch_wall -= 5.0                                     # the open batch has waited 5 s of wall time
    batches = service.stats["batches"]
    service.step(enc["lines"][150].encode())                      # a report resent: refused as a duplicate
    assert service.stats["batches"] == batches + 1 and service.batch_wall is None


def test_lines_no_receiver_writes_are_counted_and_change_no_alert(enc):
    base = [(a["a"], a["b"], a["state"]) for a in _alerts(enc["lines"])[1]]
    lines = [b"".join(line.encode() + b"\r\n" for line in enc["lines"])]        # one chunk with CRLF ends
    cut = feed.Lines(Counter())
    data = lines[0][:40_000] + b"MSG,3," + b"9" * 10_000_000 + b"\n" + lines[0][40_000:]
    got = [line for k in range(0, len(data), 65536) for line in cut.feed(data[k:k + 65536])] + cut.end()
    assert cut.counts == {"too_long": 1}
    extra = []
    for line in enc["lines"]:
        extra += [line, line]                                     # every line twice
        if line.startswith("MSG,3"):
            extra += [line.replace("MSG,3", "MSG,5", 1), line[:20] + "\x00" + line[20:]]   # other type; NUL
    service, alerts = _alerts(extra)
    assert [(a["a"], a["b"], a["state"]) for a in alerts] == base
    assert set(service.skipped) == {"duplicate_time", "other_type", "bad_time"}          # the NUL: in the date
    assert [(a["a"], a["b"], a["state"]) for a in _alerts(got)[1]] == base
