"""The live service's contract: alerts delivered whole when raised and never lost, a feed clock one bad
timestamp cannot hijack, an origin one bogus report cannot move, and a silent connection that is noticed."""
import fcntl
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import pytest

from rlstm_utils.core.errors import FeedLost, OutputError
from rlstm_utils.encounters import scenario
from rlstm_utils.feeds import feed, sbs
from rlstm_utils.surveillance.clock import FeedClock
from rlstm_utils.surveillance.conflicts import SCHEMA, AlertBook
from rlstm_utils.surveillance.service import Service, ServiceConfig
from rlstm_utils.surveillance.signals import Signals, Stop
from rlstm_utils.surveillance.sink import AlertFile

FOLLOW = [sys.executable, "-m", "rlstm_utils", "follow", "--level", "0", "--status-every", "0"]


@pytest.fixture(scope="module")
def enc(tmp_path_factory):
    """The encounter scenario (seed 7) as SBS lines, parsed records, and a file."""
    root = tmp_path_factory.mktemp("live")
    df, truth = scenario.encounters(seed=7, n_pairs=4, n_distractors=4)
    lines = list(sbs.to_sbs(df))
    path = root / "enc.sbs"
    path.write_text("\n".join(lines) + "\n")
    return {"root": root, "lines": lines, "records": list(feed.replay(path)), "path": path}


def _run(records):
    service = Service(ServiceConfig())
    for r in records:
        service.step(r)
    service.finish()
    return service


def _key(alerts):
    return [(a["a"], a["b"], a["t"], a["state"], a["predicted_horizontal_m"]) for a in alerts]


def _lines(path):
    text = path.read_text()
    assert text == "" or text.endswith("\n"), "a half line at the end"
    return [json.loads(line) for line in text.splitlines()]


# -- delivery ---------------------------------------------------------------------------------------

def test_an_alert_is_readable_by_another_process_while_the_run_goes_on_and_sigterm_stops_it_cleanly(enc):
    out, status = enc["root"] / "live.jsonl", enc["root"] / "live_status.json"
    proc = subprocess.Popen([*FOLLOW, "--replay", enc["path"], "--speed", "40", "--alerts", out, "--status", status],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists() and out.stat().st_size:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before any alert reached the file"
        seen = subprocess.run([sys.executable, "-c", f"print(open({str(out)!r}).read(), end='')"],
                              capture_output=True, text=True, check=True).stdout
        assert seen.endswith("\n") and json.loads(seen.splitlines()[0])["state"] == "new"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    alerts = _lines(out)
    opened = {a["id"] for a in alerts if a["state"] == "new"}
    closed = {a["id"]: a for a in alerts if a["state"] == "closed"}
    assert opened == set(closed), "an alert left open at SIGTERM"
    assert all(a["reason"] in ("cleared", "track_lost", "stopped") for a in closed.values())
    summary = json.loads(status.read_text())
    assert summary["alerts_open"] == 0 and summary["alerts"]["new"] == len(opened)


def test_sigint_closes_the_open_alerts_writes_the_status_and_exits_130(enc, tmp_path):
    out, status = tmp_path / "a.jsonl", tmp_path / "s.json"
    proc = subprocess.Popen([*FOLLOW, "--replay", enc["path"], "--speed", "40", "--alerts", out, "--status", status],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (out.exists() and out.stat().st_size):
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 130 and "interrupted" in err
    alerts = _lines(out)
    assert [a for a in alerts if a["state"] == "closed" and a["reason"] == "stopped"], "open alerts not closed"
    assert json.loads(status.read_text())["alerts_open"] == 0


def test_a_run_that_fails_at_start_leaves_the_alerts_file_as_it_was_and_a_new_run_appends(enc, tmp_path):
    out = tmp_path / "alerts.jsonl"
    out.write_text('{"earlier": "run"}\n')
    bad = tmp_path / "physics.json"
    bad.write_text("{not json")
    r = subprocess.run([*FOLLOW, "--replay", enc["path"], "--alerts", out, "--motion-params", bad],
                       capture_output=True, text=True)
    assert r.returncode == 3 and out.read_text() == '{"earlier": "run"}\n'
    r = subprocess.run([*FOLLOW, "--replay", enc["path"], "--alerts", out], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    lines = _lines(out)
    assert lines[0] == {"earlier": "run"} and len(lines) > 1 and lines[1]["schema"] == SCHEMA


def test_a_second_follow_on_the_same_alerts_file_is_refused_with_one_line(enc, tmp_path):
    out = tmp_path / "alerts.jsonl"
    holder = AlertFile(out)                       # as a running follow holds it
    try:
        r = subprocess.run([*FOLLOW, "--replay", enc["path"], "--alerts", out], capture_output=True, text=True)
    finally:
        holder.close()
    assert r.returncode == OutputError.exit_code
    assert r.stderr.strip().splitlines()[-1].startswith(f"error: --alerts {out}: another run is writing it")
    with open(out) as f:                          # released: the lock can be taken again
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)


def test_sighup_reopens_the_alerts_file_after_a_rotation(tmp_path):
    path = tmp_path / "alerts.jsonl"
    sink = AlertFile(path)
    sink.write_record({"n": 1})
    os.rename(path, tmp_path / "alerts.jsonl.1")          # logrotate moves it away
    with Signals(on_hup=sink.reopen) as sigs:
        with sigs.critical():
            os.kill(os.getpid(), signal.SIGHUP)            # held while a message is handled
            sink.write_record({"n": 2})                    # still the old file
        sink.write_record({"n": 3})                        # reopened after the message: the new file
    sink.close()
    assert _lines(tmp_path / "alerts.jsonl.1") == [{"n": 1}, {"n": 2}]
    assert _lines(path) == [{"n": 3}]


def test_a_stop_signal_waits_for_the_message_being_handled():
    done = []
    with Signals() as sigs, pytest.raises(Stop) as stop:
        with sigs.critical():
            os.kill(os.getpid(), signal.SIGTERM)
            done.append("whole message")
    assert done == ["whole message"] and stop.value.signum == signal.SIGTERM


def test_an_output_that_fails_is_one_error_naming_the_file_and_the_lines_before_stay_whole(tmp_path):
    sink = AlertFile(tmp_path / "a.jsonl")
    sink.write_record({"n": 1})
    os.close(sink.fd)
    sink.fd = os.open("/dev/full", os.O_WRONLY)          # every write: ENOSPC
    with pytest.raises(OutputError, match="a.jsonl: cannot write an alert .*1 lines written whole"):
        sink.write_record({"n": 2})
    sink.close()
    assert _lines(tmp_path / "a.jsonl") == [{"n": 1}]


def test_alert_ids_are_deterministic_and_unique_and_the_book_keeps_bounded_memory(enc):
    a, b = _run(enc["records"]), _run(enc["records"])
    ids = [r["id"] for r in a.alerts.written if r["state"] == "new"]
    assert ids and len(set(ids)) == len(ids)
    assert ids == [r["id"] for r in b.alerts.written if r["state"] == "new"]
    book = AlertBook(keep=3)
    for k in range(10):
        book.observe(float(k * 100), [{"a": f"A{k}", "b": "B", "t": float(k * 100), "sub_airspace": "0,0",
                                       "time_to_conflict_s": 1.0, "predicted_horizontal_m": 1.0,
                                       "predicted_vertical_m": 1.0, "predictor": "cv"}])
    assert len(book.written) == 3 and book.counts["new"] == 10 and book.counts["closed"] == 9


# -- the feed clock and the origin ------------------------------------------------------------------

def test_a_burst_of_reports_stamped_hours_ahead_is_dropped_and_changes_no_alert(enc):
    clean = _run(enc["records"])
    recs = list(enc["records"])
    positions = [k for k, r in enumerate(recs) if isinstance(r, sbs.Position)]
    k = positions[len(positions) // 3]
    glitch = [sbs.Position(recs[j].hex, recs[j].t + 5 * 3600, recs[j].lat, recs[j].lon, recs[j].alt)
              for j in positions[len(positions) // 3 - 5: len(positions) // 3]]
    hijacked = _run(recs[:k] + glitch + recs[k:])
    assert hijacked.skipped["future_time"] == 5 and hijacked.clock.jumps == 0
    assert _key(hijacked.alerts.written) == _key(clean.alerts.written)


def test_the_clock_follows_a_jump_that_persists():
    clock = FeedClock()
    for t in range(0, 100, 2):
        assert clock.admit(float(t)) is None
        clock.advance(float(t))
    later = [86_400.0 + t for t in range(0, 30, 2)]          # a recording of the next day
    verdicts = [clock.admit(t) for t in later]
    assert verdicts[0] == "future_time" and None in verdicts and clock.jumps == 1
    assert clock.now >= 86_400.0


def test_a_live_feed_refuses_reports_ahead_of_the_wall_clock():
    clock = FeedClock(live=True, wall=lambda: 1_000_000.0)
    assert clock.admit(1_000_000.0 + 3600) == "future_time"
    assert clock.admit(1_000_000.0 - 1) is None


def test_one_bogus_first_report_far_away_moves_neither_the_plane_nor_an_alert(enc):
    clean = _run(enc["records"])
    first = next(r for r in enc["records"] if isinstance(r, sbs.Position))
    bogus = sbs.Position("BAD001", first.t - 1.0, first.lat + 40.0, first.lon + 60.0, first.alt)
    moved = _run([bogus, *enc["records"]])
    assert moved.tracks.grid.origin == clean.tracks.grid.origin
    assert _key(moved.alerts.written) == _key(clean.alerts.written)


def test_origin_given_explicitly_is_used_and_reported(enc):
    service = Service(ServiceConfig(), origin=(36.0, 120.0))
    for r in enc["records"][:200]:
        service.step(r)
    assert service.summary()["origin"] == [36.0, 120.0]


# -- liveness ----------------------------------------------------------------------------------------

class SilentServer:
    """Accepts connections on 127.0.0.1, sends ``lines`` on each (and ``tail``, no line end), then keeps it
    open and says nothing."""

    def __init__(self, lines, connections=2, tail=b""):
        self.lines, self.connections, self.tail = lines, connections, tail
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.sock.settimeout(10)
        self.port = self.sock.getsockname()[1]
        self.held = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        try:
            for _ in range(self.connections):
                conn, _ = self.sock.accept()
                conn.sendall(b"".join(line.encode() + b"\r\n" for line in self.lines) + self.tail)
                self.held.append(conn)            # half-open from the client's side: silent, never closed
        except OSError:
            pass


def test_a_silent_half_open_connection_is_dropped_and_retried(enc):
    server = SilentServer(enc["lines"][:50])
    events = Counter()
    t0, lines = time.monotonic(), []
    with pytest.raises(FeedLost, match="lost after 100 lines"):
        for line in feed.tcp_lines("127.0.0.1", server.port, reconnect=1, backoff=0.05, timeout=0.1,
                                   events=events, idle_timeout=0.5):
            lines.append(line)
    assert time.monotonic() - t0 < 20
    # two connections deliver 50 lines each and fall silent; the third (accepted by the kernel's backlog)
    # delivers nothing: a failed attempt, and with --reconnect 1 the end: the feed is lost
    assert events["idle_drops"] == events["connected"] == 3 and events["reconnects"] == 2
    assert sum(1 for line in lines if line) == 100
    for conn in server.held:
        conn.close()


def test_the_status_says_when_the_feed_is_silent():
    service = Service(ServiceConfig(silent_after_s=0.2))
    service.step(b"")
    assert service.summary()["feed_silent"] is False
    time.sleep(0.3)
    service.step(b"")                               # heartbeats are not data
    assert service.summary()["feed_silent"] is True


def test_a_fifo_with_no_reader_is_one_error_not_a_hang(tmp_path):
    fifo = tmp_path / "alerts.fifo"
    os.mkfifo(fifo)
    with pytest.raises(OutputError, match="a FIFO with no reader; start the reader first"):
        AlertFile(fifo)


def test_a_last_line_cut_mid_longitude_is_counted_as_truncated_not_parsed(enc, tmp_path):
    fields = enc["lines"][-1].split(",")                # a position line: field 16 is the longitude
    cut = ",".join(fields[:15] + [fields[15][:3]])      # cut after its first digits, no line end
    path = tmp_path / "cut.sbs"
    path.write_text("\n".join(enc["lines"][:-1]) + "\n" + cut)              # no line end after it
    counts = Counter()
    recs = list(feed.replay(path, counts=counts))
    assert counts["truncated"] == 1 and len(recs) == len(enc["records"]) - 1
    path.write_text("\n".join(enc["lines"]))                                 # a whole last line, no line end
    counts = Counter()
    assert len(list(feed.replay(path, counts=counts))) == len(enc["records"]) and not counts


@pytest.mark.heavy
def test_a_calibration_file_that_cannot_be_written_is_one_error(enc, tmp_path, monkeypatch, capsys):
    import errno

    from rlstm_utils.cli import main
    from rlstm_utils.core import paths

    def full(path, write):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(paths, "write_atomic", full)
    code = main(["follow", "--replay", str(enc["path"]), "--calibration", str(tmp_path / "radius.json")])
    err = capsys.readouterr().err
    assert code == OutputError.exit_code and "cannot be written (No space left on device)" in err
    assert "Traceback" not in err


def test_a_first_report_stamped_hours_ahead_does_not_hold_back_every_batch(enc):
    """The clock follows the real feed back from one bogus first report, and the batch opened on the bogus
    time ends then (it once never ended: no prediction, no alert)."""
    clean = _run(enc["records"])
    first = next(r for r in enc["records"] if isinstance(r, sbs.Position))
    bogus = sbs.Position(first.hex, first.t + 5 * 3600, first.lat, first.lon, first.alt)
    moved = _run([bogus, *enc["records"]])
    assert moved.clock.jumps == 1
    assert [(a["a"], a["b"], a["state"]) for a in moved.alerts.written] == \
        [(a["a"], a["b"], a["state"]) for a in clean.alerts.written]


def test_a_write_cut_short_by_a_full_disk_leaves_only_whole_lines(tmp_path, monkeypatch):
    path = tmp_path / "a.jsonl"
    sink = AlertFile(path)
    sink.write_record({"n": 1})
    real = os.write

    def half_then_full(fd, data):
        if len(data) > 4:
            real(fd, data[: len(data) // 2])
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "write", half_then_full)
    with pytest.raises(OutputError, match="No space left"):
        sink.write_record({"n": 2, "text": "a longer record"})
    monkeypatch.setattr(os, "write", real)
    sink.write_record({"n": 3})                      # a next record appends cleanly
    sink.close()
    assert _lines(path) == [{"n": 1}, {"n": 3}]


def test_status_is_never_written_over_a_device_a_fifo_or_another_runs_alerts_and_a_symlink_stays(tmp_path):
    from rlstm_utils.surveillance.sink import status_target

    fifo = tmp_path / "s.fifo"
    os.mkfifo(fifo)
    with pytest.raises(OutputError, match="not a regular file"):
        status_target(fifo)
    with pytest.raises(OutputError, match="not a regular file"):
        status_target(Path("/dev/null"))
    held = AlertFile(tmp_path / "other.jsonl")
    try:
        with pytest.raises(OutputError, match="another run is writing it"):
            status_target(tmp_path / "other.jsonl")
    finally:
        held.close()
    link = tmp_path / "link.json"
    link.symlink_to(tmp_path / "real.json")
    assert status_target(link) == tmp_path / "real.json"


def test_reports_far_from_the_planes_origin_are_counted_and_warned_about(enc, caplog):
    import logging

    service = Service(ServiceConfig(), origin=(-36.0, -60.0))          # near the antipode of the traffic
    with caplog.at_level(logging.WARNING, logger="rlstm_utils.surveillance.tracks"):
        for r in enc["records"][:100]:
            service.step(r)
    assert service.tracks.events["far_from_origin"] > 0 and caplog.text.count("give --origin near") == 1
    assert _run(enc["records"]).tracks.events["far_from_origin"] == 0


# -- how a live feed ends ------------------------------------------------------------------------------

class ClosingServer:
    """Accepts up to ``connections`` connections on 127.0.0.1, sends ``payload`` on each and closes it."""

    def __init__(self, payload: bytes, connections: int = 1000):
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.sock.settimeout(10)
        self.port = self.sock.getsockname()[1]
        self.payload, self.connections = payload, connections
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        try:
            for _ in range(self.connections):
                conn, _ = self.sock.accept()
                with conn:
                    conn.sendall(self.payload)
        except OSError:
            pass
        finally:
            self.sock.close()


QUICK = ["follow", "--probe", "radius", "--level", "0", "--status-every", "0"]


def test_a_live_feed_lost_for_good_exits_6_with_reason_feed_lost_and_a_replay_end_stays_0(enc, tmp_path):
    from rlstm_utils.cli import main

    server = ClosingServer("".join(line + "\r\n" for line in enc["lines"]).encode(), connections=1)
    out, status = tmp_path / "a.jsonl", tmp_path / "s.json"
    rc = main([*QUICK, "--sbs", f"127.0.0.1:{server.port}", "--alerts", str(out), "--status", str(status)])
    assert rc == FeedLost.exit_code == 6
    summary = json.loads(status.read_text())
    assert summary["reason"] == "feed_lost" and summary["reports"] == len(enc["records"]) - 78  # 78 callsigns
    closed = [a for a in _lines(out) if a["state"] == "closed"]
    assert closed and {a["reason"] for a in closed} <= {"cleared", "track_lost", "feed_lost"}
    assert main([*QUICK, "--replay", str(enc["path"]), "--status", str(status)]) == 0
    assert json.loads(status.read_text())["reason"] == "end_of_input"


def test_a_server_that_accepts_and_closes_at_once_uses_up_the_reconnect_attempts(enc):
    server = ClosingServer(enc["lines"][0].encode()[:30])          # half a line, then the close
    events, counts = Counter(), Counter()
    with pytest.raises(ConnectionError, match="sent not one whole line") as err:
        list(feed.tcp_lines("127.0.0.1", server.port, reconnect=3, backoff=0.001, timeout=0.2, events=events,
                            idle_timeout=1.0, counts=counts, deadline=time.monotonic() + 8))
    assert not isinstance(err.value, FeedLost)
    assert events["connected"] == 3 and events["reconnects"] == 2 and counts["truncated"] == 3


def test_the_wait_before_reconnecting_doubles_is_bounded_and_jittered():
    low, high = (lambda: 0.0), (lambda: 0.999999)
    assert [feed.backoff_wait(1.0, k, rng=high) for k in (0, 1, 2)] == pytest.approx([1, 2, 4], rel=1e-5)
    assert feed.backoff_wait(1.0, 2, rng=low) == 2.0 and feed.backoff_wait(1.0, 40, rng=high) <= 60.0


def test_half_a_line_dropped_at_the_idle_timeout_is_counted_as_truncated(enc):
    server = SilentServer(enc["lines"][:5], connections=1, tail=enc["lines"][5][:30].encode())
    counts = Counter()
    lines = []
    with pytest.raises(FeedLost, match="lost after 5 lines"):
        for line in feed.tcp_lines("127.0.0.1", server.port, timeout=0.1, idle_timeout=0.3, counts=counts):
            lines.append(line)
    assert counts["truncated"] == 1 and sum(1 for line in lines if line) == 5
    for conn in server.held:
        conn.close()


def test_a_status_to_a_stdout_whose_reader_went_away_is_one_error_not_a_traceback(enc, monkeypatch, capsys):
    import errno

    from rlstm_utils.cli import main

    class Gone:
        def write(self, text):
            raise BrokenPipeError(errno.EPIPE, "Broken pipe")

        def flush(self):
            pass

    monkeypatch.setattr(sys, "stdout", Gone())
    assert main([*QUICK, "--replay", str(enc["path"]), "--status", "-"]) == OutputError.exit_code
    assert "error: --status -: cannot be written (Broken pipe)" in capsys.readouterr().err


def test_one_stamp_a_day_ahead_holds_a_paced_replay_back_a_minute_at_most():
    class Rec(tuple):
        t = property(lambda self: self[0])

    now = [0.0]
    records = [Rec((t,)) for t in (0.0, 1.0, 86_400.0, 2.0, 3.0)]
    out = list(feed.paced(records, speed=10.0, sleep=lambda s: now.__setitem__(0, now[0] + s), clock=lambda: now[0]))
    assert out == records and now[0] == pytest.approx((1.0 + feed.MAX_STEP_S + 1.0) / 10.0)   # 0-1, the stamp, 2-3
