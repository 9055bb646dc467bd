"""The surveillance system end to end: loopback TCP feed, alerts against the truth, bounded memory."""
import json
import socket
import threading
from collections import Counter
from datetime import datetime

import numpy as np
import pandas as pd
import pytest

from rlstm_utils.cli import main
from rlstm_utils.core.errors import FeedError, FeedLost
from rlstm_utils.encounters import scenario
from rlstm_utils.feeds import feed, sbs
from rlstm_utils.surveillance import calibration, predict
from rlstm_utils.surveillance.service import Service, ServiceConfig
from rlstm_utils.surveillance.tracks import TrackConfig

GARBAGE = [b"\xff\xfe garbage", b"MSG,3,1,1,4AC8", b"MSG,3,1,1,ZZZZZZ,1,2026/01/01,00:00:01.000,,,,100,,,36.1,120.1",
           b"MSG,3,1,1,ABCDEF,1,2026/01/01,00:00:01.000,,,,100,,,95.0,120.1,,,,,,", b"hello world"]
GARBAGE_KINDS = {"garbled": 1, "truncated": 1, "bad_ident": 1, "out_of_range": 1, "not_sbs": 1}


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A small encounter scenario as SBS lines with garbage mixed in, its truth, and a calibration file."""
    root = tmp_path_factory.mktemp("surv")
    df, truth = scenario.encounters(seed=7, n_pairs=4, n_distractors=4)
    lines = [line.encode() for line in sbs.to_sbs(df)]
    for k, g in enumerate(GARBAGE):
        lines.insert(50 + 97 * k, g)
    return {"root": root, "df": df, "truth": truth, "lines": lines, "calibration": root / "radius.json"}


class LineServer:
    """Serves one list of lines per accepted connection on 127.0.0.1, then stops listening."""

    def __init__(self, connections):
        self.connections = connections
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.sock.settimeout(120)      # the first follow of the module calibrates before it connects
        self.port = self.sock.getsockname()[1]
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        try:
            for lines in self.connections:
                conn, _ = self.sock.accept()
                with conn:
                    conn.sendall(b"".join(line + b"\r\n" for line in lines))
        finally:
            self.sock.close()


def follow(*argv):
    """``python -m rlstm_utils follow ...`` in-process, through the main dispatcher; the exit status."""
    return main(["follow", *map(str, argv)])


def _seconds(iso):
    return datetime.fromisoformat(iso).timestamp() - sbs.DEFAULT_BASE.timestamp()


def _check_alerts(alerts, truth):
    pairs = {tuple(sorted(p)): r for p, r in zip(zip(truth.a_hex, truth.b_hex), truth.itertuples())}
    los = truth[truth.los]
    assert len(los) >= 2
    for r in los.itertuples():
        new = [a for a in alerts if tuple(sorted((a["a"], a["b"]))) == tuple(sorted((r.a_hex, r.b_hex)))
               and a["state"] == "new"]
        assert new and _seconds(new[0]["t"]) < r.t_cpa, f"no alert before the closest approach of {r.a}/{r.b}"
    for a in alerts:
        row = pairs.get(tuple(sorted((a["a"], a["b"]))))
        assert row is None or row.planned != "distractor", f"distractor pair alerted: {a}"
        assert set(a) >= {"t", "a", "b", "sub_airspace", "time_to_conflict_s", "predicted_horizontal_m",
                          "predicted_vertical_m", "predictor", "state"}


def test_loopback_feed_alerts_before_closest_approach(world):
    server = LineServer([world["lines"]])
    out, status = world["root"] / "alerts.jsonl", world["root"] / "status.json"
    rc = follow("--sbs", f"127.0.0.1:{server.port}", "--alerts", out, "--status", status,
                "--calibration", world["calibration"], "--level", 0.5)
    assert rc == FeedLost.exit_code                     # the server closed: a live feed lost, not an end
    alerts = [json.loads(line) for line in out.read_text().splitlines()]
    _check_alerts(alerts, world["truth"])
    summary = json.loads(status.read_text())
    for kind, n in GARBAGE_KINDS.items():
        assert summary["skipped"][kind] == n
    assert summary["reports"] == len(world["df"])
    assert {a["state"] for a in alerts} >= {"new", "closed"}
    opened = [a["id"] for a in alerts if a["state"] == "new"]
    assert sorted(opened) == sorted(a["id"] for a in alerts if a["state"] == "closed")   # all closed at exit
    assert summary["reason"] == "feed_lost"


def test_dropped_connection_resumes_with_reconnect(world):
    lines = world["lines"]
    half = len(lines) // 2
    server = LineServer([lines[:half], lines[half:]])
    status = world["root"] / "status2.json"
    rc = follow("--sbs", f"127.0.0.1:{server.port}", "--reconnect", 2, "--backoff", 0.05,
                "--status", status, "--calibration", world["calibration"], "--level", 0.5)
    assert rc == FeedLost.exit_code                  # both connections served, then no server: lost
    summary = json.loads(status.read_text())
    assert summary["reports"] == len(world["df"])    # the line cut at the drop is lost only if split
    server.thread.join(5)


def test_without_reconnect_a_drop_ends_the_run(world):
    lines = world["lines"]
    server = LineServer([lines[:300], lines[300:]])
    status = world["root"] / "status3.json"
    assert follow("--sbs", f"127.0.0.1:{server.port}", "--status", status, "--level", 0) == FeedLost.exit_code
    summary = json.loads(status.read_text())
    assert summary["messages"] < 300 and summary["reason"] == "feed_lost"
    socket.create_connection(("127.0.0.1", server.port)).close()   # let the server finish
    server.thread.join(5)


def test_no_server_is_an_error(world):
    s = socket.create_server(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    assert follow("--sbs", f"127.0.0.1:{port}", "--level", 0) == FeedError.exit_code


def test_replay_of_sbs_and_csv(world):
    sbs_path, csv_path = world["root"] / "enc.sbs", world["root"] / "enc.csv"
    sbs.write_sbs(world["df"], sbs_path)
    world["df"].to_csv(csv_path, index=False)
    for path in (sbs_path, csv_path):
        out = world["root"] / f"alerts-{path.suffix[1:]}.jsonl"
        assert follow("--replay", path, "--alerts", out, "--calibration", world["calibration"],
                      "--level", 0.5) == 0
        _check_alerts([json.loads(line) for line in out.read_text().splitlines()], world["truth"])


def test_write_scenario(tmp_path):
    info = scenario.write(tmp_path / "x.csv", seed=3, sbs_path=tmp_path / "x.sbs", n_pairs=2, n_distractors=1)
    truth = pd.read_csv(info["truth"])
    assert info["uavs"] == 5 and info["losses"] == int(truth.los.sum()) >= 1
    assert sum(1 for _ in feed.replay(tmp_path / "x.sbs")) == info["sbs_lines"]


def endless(n_lines, life=5, dt=2.0, start=1_767_225_600.0):
    """Short-lived tracks: every second a new ident appears and reports ``life`` times."""
    k = 0
    while k < n_lines:
        second = k // life
        for j in range(life):
            ident = second - j
            if ident < 0:
                continue
            t = start + second * 1.0
            stamp = datetime.fromtimestamp(t, tz=sbs.DEFAULT_BASE.tzinfo)
            d, c = stamp.strftime("%Y/%m/%d"), stamp.strftime("%H:%M:%S.000")
            lat = 36.0 + (ident % 100) * 0.01 + j * 1e-4
            lon = 120 + ident % 7 * 0.01
            yield f"MSG,3,1,1,{ident % 0xFFFFFF:06X},1,{d},{c},{d},{c},,300,,,{lat:.6f},{lon:.6f},,,,,,"
            k += 1


def test_endless_feed_keeps_tracks_bounded():
    service = Service(ServiceConfig(tracks=TrackConfig(expire_s=20.0), tick_s=5.0, status_every_s=0))
    peak, pool = 0, 0
    for k, line in enumerate(endless(20_000)):
        service.step(line)
        if k % 500 == 0:
            peak, pool = max(peak, len(service.tracks)), max(pool, len(service.tracks.buf))
    service.finish()
    assert service.stats["reports"] > 15_000
    assert service.tracks.events["new"] > 3_000 and service.tracks.events["expired"] > 3_000
    assert peak <= 40 and pool <= 256


def test_parser_fuzz_never_raises():
    rng = np.random.default_rng(0)
    good = "MSG,3,1,1,4AC8B3,1,2019/12/10,19:10:46.320,2019/12/10,19:10:47.789,,36017,,,51.1001,10.1915,,,,,,"
    lines = [bytes(rng.integers(0, 256, rng.integers(0, 120)).astype(np.uint8)) for _ in range(3000)]
    lines += [good[:k] for k in range(len(good))]
    lines += [good.replace(",", ",x", int(i)) for i in rng.integers(1, 20, 200)]
    lines += ["".join(rng.choice(list("MSG,3.0123456789:/ABCDEF-"), rng.integers(0, 150))) for _ in range(3000)]
    counts = Counter()
    records = list(sbs.parse(lines, counts))
    for r in records:
        assert abs(r.lat) <= 90 and abs(r.lon) <= 180 and np.isfinite(r.t)
    assert counts["garbled"] > 1000 and counts["truncated"] > 10 and sum(counts.values()) > 5000
    service = Service(ServiceConfig(status_every_s=0))
    for line in lines:
        service.step(line)
    service.finish()


def test_saved_radii_are_reused_only_for_what_they_were_calibrated_for(tmp_path, monkeypatch, caplog):
    """--calibration's file is read back for the same predictor, settings, level and calibration flights;
    any difference (a motion model fitted to other settings, another level) recalibrates, with a warning."""
    path, calls = tmp_path / "radius.json", []
    real = calibration.calibrate

    def counting(*a, **kw):
        calls.append(1)
        return real(*a, **kw)

    monkeypatch.setattr(calibration, "calibrate", counting)
    first = calibration.radius_for(predict.motion("cv", m=4), 0.5, path, n_trajectories=3)
    assert len(calls) == 1 and json.loads(path.read_text())["calibrated_for"]["predictor"]["params"] == {"m": 4}
    assert calibration.radius_for(predict.motion("cv", m=4), 0.5, path, n_trajectories=3) == first and len(calls) == 1
    with caplog.at_level("WARNING"):
        other = calibration.radius_for(predict.motion("cv", m=8), 0.5, path, n_trajectories=3)
    assert len(calls) == 2 and "recalibrating cv at 0.5" in caplog.text and other != first
    calibration.radius_for(predict.motion("cv", m=8), 0.6, path, n_trajectories=3)
    calibration.radius_for(predict.motion("cv", m=8), 0.6, path, n_trajectories=4)
    calibration.radius_for(predict.motion("cv", m=8), 0.6, path, seed=7, n_trajectories=4)
    assert len(calls) == 5
    old = json.loads(path.read_text())
    old.pop("calibrated_for")                      # a file written before the key was recorded
    path.write_text(json.dumps(old))
    caplog.clear()
    with caplog.at_level("WARNING"):
        calibration.radius_for(predict.motion("cv", m=8), 0.6, path, seed=7, n_trajectories=4)
    assert len(calls) == 6 and "an older file" in caplog.text and "calibrated_for" in path.read_text()


def test_describe_tells_networks_apart_by_their_weights():
    from rlstm_utils.learning import models

    class Net:
        name = "net"

        def __init__(self, seed):
            self.model = models.build("lstm", 1, seeds=[seed])

    a, b = predict.describe(Net(0)), predict.describe(Net(1))
    assert a == predict.describe(Net(0)) and a["weights"] != b["weights"]
    adapter = predict.describe(predict.LearnedAdapter(Net(0), repeat=0))
    assert adapter["predictor"] == a and adapter["repeat"] == 0


def test_describe_tells_mixtures_apart_by_what_their_calibration_depends_on():
    """calibrate() sees a mixture's validation weights (val_mse, pseudo, power), not only its experts."""
    import numpy as np

    from rlstm_utils.predictors.mixture import OnlineMixture
    from rlstm_utils.predictors.motion import MotionPredictor
    from rlstm_utils.surveillance.mixture_adapter import MixtureAdapter

    def mix(val_mse, pseudo, m=4):
        experts = [MotionPredictor.named("cv", m=m), MotionPredictor.named("kf")]
        return predict.describe(MixtureAdapter(OnlineMixture("mix", experts, np.array(val_mse), pseudo=pseudo)))

    base = mix([[1.0, 1.0], [4.0, 4.0]], 5.0)
    assert base == mix([[1.0, 1.0], [4.0, 4.0]], 5.0)
    assert base != mix([[9.0, 9.0], [1.0, 1.0]], 5.0) and base != mix([[1.0, 1.0], [4.0, 4.0]], 50.0)
    assert base != mix([[1.0, 1.0], [4.0, 4.0]], 5.0, m=8)                  # an expert's settings
    assert base["mixture"]["val_mse"] == [[1.0, 1.0], [4.0, 4.0]]


def test_status_lines_follow_status_every(world, caplog):
    """A status line (reports/s, tracks, latency, skips, alerts) is logged once status_every_s wall seconds
    have passed since the last; 0 logs none. The interval here is a nanosecond, so a line is due at every
    report after the first and the test does not depend on the machine's speed."""
    path = world["root"] / "status.sbs"
    sbs.write_sbs(world["df"], path)
    lines = path.read_text().splitlines()

    def status_lines(every):
        caplog.clear()
        service = Service(ServiceConfig(status_every_s=every))
        with caplog.at_level("INFO", logger="rlstm_utils.surveillance.service"):
            for line in lines:
                service.step(line)
            service.finish()
        return [r.getMessage() for r in caplog.records if "reports/s;" in r.getMessage()]

    busy = status_lines(1e-9)
    assert len(busy) > len(lines) // 2
    assert "tracks" in busy[-1] and "latency p50/p95/p99" in busy[-1] and "alerts" in busy[-1]
    assert status_lines(0) == []


def test_status_every_takes_zero_and_refuses_negatives(world, capsys):
    """--status-every 0 turns the periodic status lines off (as chapter 7's runs do); a negative is an error."""
    path = world["root"] / "quiet.sbs"
    sbs.write_sbs(world["df"], path)
    assert follow("--replay", path, "--level", 0, "--status-every", 0) == 0
    assert follow("--replay", path, "--level", 0, "--status-every", -1) == 2
    assert "--status-every" in capsys.readouterr().err


@pytest.mark.parametrize("content", ['{"lags": [1, 2], "horizontal": [3', "[1, 2]", '{"model": "mine"}',
                                     b"\xd0\xcf\x11"])
def test_a_calibration_file_that_is_not_ours_is_an_error_and_left_alone(world, tmp_path, capsys, content):
    path = tmp_path / "radius.json"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    before = path.read_bytes()
    sbs_path = tmp_path / "enc.sbs"
    sbs.write_sbs(world["df"], sbs_path)
    assert follow("--replay", sbs_path, "--calibration", path, "--probe", "radius", "--level", 0.5) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "error-radii file" in err and "Traceback" not in err
    assert path.read_bytes() == before
