"""Beast binary input (``follow --beast``): the framing, hand-checked frames, and a real recorded flight decoded
as rs1090 decoded it, through a loopback socket into the service."""
import json
import socket
import threading
from collections import Counter
from pathlib import Path

import pytest

from rlstm_utils.core.errors import FeedLost
from rlstm_utils.feeds import beast, feed
from rlstm_utils.feeds.sbs import Callsign, Position, Velocity
from rlstm_utils.surveillance.service import Service, ServiceConfig

# pyModeS's documented examples: an even/odd airborne position pair, a velocity, an identification
EVEN, ODD = "8D40621D58C382D690C8AC2863A7", "8D40621D58C386435CC412692AD6"
VELOCITY, IDENT = "8D485020994409940838175B284F", "8D4840D6202CC371C32CE0576098"


def record(frame_hex: str, ticks: int) -> bytes:
    """One Beast record as a receiver writes it (every 0x1a in the body doubled)."""
    frame = bytes.fromhex(frame_hex)
    body = ticks.to_bytes(6, "big") + b"\x80" + frame
    return b"\x1a" + {7: b"2", 14: b"3"}[len(frame)] + body.replace(b"\x1a", b"\x1a\x1a")


def test_records_are_cut_from_any_chunking_with_escapes_and_garbage_counted():
    stream = b"noise" + record(EVEN, 0x1A1A1A) + b"\x1a\x39" + record(ODD, 0x1A) + record(IDENT, 7)
    for size in (1, 3, 64):
        counts = Counter()
        frames = beast.Frames(counts)
        got = [r for k in range(0, len(stream), size) for r in frames.feed(stream[k:k + size])]
        assert [(t, f.hex().upper()) for t, _, f in got] == [(0x1A1A1A, EVEN), (0x1A, ODD), (7, IDENT)]
        assert counts["beast_garbled"] == 2          # the noise, and 0x1a '9' (no record type): once each


def test_a_record_cut_short_by_the_next_is_dropped_and_the_next_kept():
    counts = Counter()
    cut = record(EVEN, 5)[:12]
    got = beast.Frames(counts).feed(cut + record(ODD, 6))
    assert [f.hex().upper() for _, _, f in got] == [ODD] and counts["beast_garbled"] == 1


def test_hand_checked_frames_decode_to_the_messages_sbs_gives():
    counts = Counter()
    d = beast.Decoder(counts)
    assert d.decode(bytes.fromhex(EVEN), 1457996402.0) is None and counts["no_position_fix"] == 1
    p = d.decode(bytes.fromhex(ODD), 1457996400.0)
    assert isinstance(p, Position) and p.hex == "40621D"
    assert p.lat == pytest.approx(52.2572, abs=1e-4) and p.lon == pytest.approx(3.9194, abs=1e-4)
    assert p.alt == pytest.approx(38000 * 0.3048)
    v = d.decode(bytes.fromhex(VELOCITY), 1.0)
    assert isinstance(v, Velocity) and v.speed == pytest.approx(159 * 0.514444) and v.track == pytest.approx(182.88,
                                                                                                             abs=0.01)
    assert v.vrate == pytest.approx(-832 * 0.00508)
    assert d.decode(bytes.fromhex(IDENT), 2.0) == Callsign("4840D6", 2.0, "KLM1023")
    flipped = bytes.fromhex(EVEN)[:5] + bytes([bytes.fromhex(EVEN)[5] ^ 0x01]) + bytes.fromhex(EVEN)[6:]
    assert d.decode(flipped, 3.0) is None and counts["bad_crc"] == 1
    assert d.decode(bytes.fromhex("5d3981e46dc8eb"), 4.0) is None and counts["other_format"] == 1   # DF11


def _sample(n=6000):
    import traffic.data.samples as s

    path = Path(s.__file__).parent / "rs1090" / "full_flight_short.jsonl"
    with open(path) as f:
        return [json.loads(line) for _, line in zip(range(n), f)]


@pytest.mark.parametrize("window", ["taxiing", "take-off"])
def test_a_recorded_flight_decodes_where_rs1090_put_it(window):
    """traffic's rs1090 sample (an airliner at Paris CDG): its first 6,000 frames (taxiing), or minutes 13.5-18
    (the take-off, surface frames then airborne ones, with no receiver site: no surface fix): every position we
    decode is rs1090's to 1e-5 degrees, and we miss at most 2 % of those it placed after our first fix (taxiing:
    surface positions against the airport as the receiver's site). A surface frame paired with an airborne one
    gave a first fix 30 degrees off."""
    rows = _sample() if window == "taxiing" else _sample(30_000)
    if window == "take-off":
        t0 = rows[0]["timestamp"]
        rows = [r for r in rows if 13.5 * 60 <= r["timestamp"] - t0 < 18 * 60]
    counts = Counter()
    d = beast.Decoder(counts, ref=(49.0, 2.55) if window == "taxiing" else None)
    ours, theirs = {}, {}
    for k, r in enumerate(rows):
        m = d.decode(bytes.fromhex(r["frame"]), r["timestamp"])
        if isinstance(m, Position):
            ours[k] = (m.lat, m.lon)
        if r.get("latitude") is not None:
            theirs[k] = (r["latitude"], r["longitude"])
    assert len(ours) > (500 if window == "taxiing" else 150)
    assert all(abs(ours[k][0] - theirs[k][0]) < 1e-5 and abs(ours[k][1] - theirs[k][1]) < 1e-5 for k in ours)
    first = min(ours)
    placed_later = [k for k in theirs if k > first]
    assert sum(k in ours for k in placed_later) >= 0.98 * len(placed_later), counts


def _serve(data: bytes) -> int:
    srv = socket.create_server(("127.0.0.1", 0))

    def send():
        conn, _ = srv.accept()
        with conn:
            conn.sendall(data)
        srv.close()
    threading.Thread(target=send, daemon=True).start()
    return srv.getsockname()[1]


def test_a_beast_feed_over_tcp_makes_a_track_in_the_service():
    rows = [r for r in _sample(3000) if r["df"] == "17"][:400]
    t0 = rows[0]["timestamp"]
    data = b"".join(record(r["frame"], round((r["timestamp"] - t0) * 12e6)) for r in rows)
    port = _serve(data)
    service = Service(ServiceConfig(status_every_s=0, live=False))
    counts = Counter()
    cut = lambda c: beast.Cutter(c, clock="receiver", ref=(49.0, 2.55))          # noqa: E731
    with pytest.raises(FeedLost, match="lost after 400 Beast records"):      # the receiver closed: a live feed lost
        for msg in feed.tcp_lines("127.0.0.1", port, counts=counts, cutter=cut):
            service.step(msg)
    service.finish()
    s = service.summary()
    assert s["tracks_started"] == 1 and s["reports"] > 50 and service.tracks.callsign[0].strip()
    assert not counts["beast_garbled"] and not counts["bad_crc"]


def test_follow_beast_reads_a_paced_receiver_and_ends_as_a_live_feed_lost(tmp_path):
    """``follow --beast`` on 4 s of the airborne flight sent at its own pace (stamped on arrival, as dump1090
    does): a track with reports, its callsign; the receiver closing is a live feed lost (exit 6)."""
    import time

    import traffic.data.samples as s

    from rlstm_utils.cli import main
    path = Path(s.__file__).parent / "rs1090" / "full_flight_short.jsonl"
    with open(path) as f:
        rows = [json.loads(line) for line in f]
    start = rows[0]["timestamp"] + 20 * 60                     # 20 minutes in: climbing out of Paris
    rows = [r for r in rows if start <= r["timestamp"] < start + 4.0]
    srv = socket.create_server(("127.0.0.1", 0))

    def send():
        conn, _ = srv.accept()
        with conn:
            t0 = time.monotonic()
            for r in rows:
                time.sleep(max(0.0, r["timestamp"] - start - (time.monotonic() - t0)))
                conn.sendall(record(r["frame"], round((r["timestamp"] - start) * 12e6)))
        srv.close()
    threading.Thread(target=send, daemon=True).start()
    status = tmp_path / "status.json"
    code = main(["follow", "--beast", f"127.0.0.1:{srv.getsockname()[1]}", "--status", str(status)])
    s = json.loads(status.read_text())
    assert code == 6 and s["reason"] == "feed_lost"
    assert s["tracks_started"] == 1 and s["reports"] >= 4 and "bad_crc" not in s["skipped"], s["skipped"]
